#!/usr/bin/env bash
# Screenshot of the labeling app under Xvfb after a few real clicks and keys.
#
#   scripts/screenshot.sh [DATASET_DIR] [OUT_PNG]
#
# Needs: apt-get install -y xvfb imagemagick xdotool mesa-vulkan-drivers libvulkan1 (see xvfb_app.sh)
# The dataset is copied to a temporary folder first, so the clicks never change it.
set -euo pipefail

source "$(dirname "$0")/xvfb_app.sh"
dataset="${1:-$repo/assets/samples}"
out="${2:-$repo/target/screenshot.png}"
start_app "$dataset"

click() { xdotool mousemove "$1" "$2" click 1; sleep 0.4; }
key() { xdotool key "$@"; sleep 0.3; }

# A yellow dashed lane band: lane tool, class 5, three centre-line clicks, Enter.
key l
key 5
click 900 150
click 905 450
click 915 800
key Return
# A parking-slot polygon with four clicks, closed by clicking the first corner.
# The tool key first: it clears the selection, so the class key then sets only the next region's class.
key p
key 1
click 420 300
click 520 300
click 520 330
click 420 330
click 420 300
# Select it and hover a vertex so the handles and the cursor readout show.
key v
click 470 315
xdotool mousemove 520 300
sleep 1

mkdir -p "$(dirname "$out")"
import -window root "$out"
echo "wrote $out"
