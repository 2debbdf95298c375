#!/usr/bin/env bash
# Screenshots of the reviewer's views under Xvfb, after real clicks: the model's
# overlay, the error view, the compare view (side by side), the dataset panel and
# the per-image table.
#
#   scripts/screenshot_review.sh [DATASET_DIR] [OUT_DIR]
#
# Needs: apt-get install -y xvfb imagemagick xdotool mesa-vulkan-drivers libvulkan1 (see xvfb_app.sh)
# The dataset is copied to a temporary folder first, so the run never changes it.
# Coordinates are for a 1400 x 900 window at 1 pixel per point, with the default
# model's metrics (two lines of calibration record) shown in the Models tab.
set -euo pipefail

source "$(dirname "$0")/xvfb_app.sh"
dataset="${1:-$repo/assets/samples}"
out="${2:-$repo/target/screenshots}"
start_app "$dataset"

mkdir -p "$out"
shot() { sleep 1; import -window root "$out/$1.png"; echo "wrote $out/$1.png"; }
# Move first, then click: a press in the same frame as the first move after an
# idle spell is not seen as a click.
click() { xdotool mousemove "$1" "$2"; sleep 0.3; xdotool click 1; sleep 0.5; }
wheel_up() { xdotool mousemove "$1" "$2"; sleep 0.3; for _ in $(seq "$3"); do xdotool click 4; sleep 0.05; done; sleep 0.5; }

# Models tab, run the default model on all 10 images in the background.
click 1127 60
click 1212 418
sleep 8
# The prediction as an overlay.
click 1036 468
shot overlay
# The error view instead: correct green, missed red, spurious blue.
click 1036 468
click 1036 560
shot error_view
# Labels vs the model side by side, zoomed in (both panes follow one zoom).
click 1036 560
click 1112 610
click 1143 655
click 1084 706
wheel_up 306 464 2
shot compare
# Compare off, the dataset panel: Table III, IoU bars, confusion matrix.
click 1046 610
click 1200 711
shot dataset
# The per-image table, worst image first.
click 45 577
shot per_image
