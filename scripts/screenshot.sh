#!/usr/bin/env bash
# Screenshot of the labeling app under Xvfb after a few real clicks and keys.
#
#   scripts/screenshot.sh [DATASET_DIR] [OUT_PNG]
#
# Needs: apt-get install -y xvfb imagemagick xdotool mesa-vulkan-drivers libvulkan1
# The dataset is copied to a temporary folder first, so the clicks never change it.
set -euo pipefail

repo="$(cd "$(dirname "$0")/.." && pwd)"
dataset="${1:-$repo/assets/samples}"
out="${2:-$repo/target/screenshot.png}"
binary="$repo/target/release/psvmark"
[ -x "$binary" ] || (cd "$repo" && cargo build --release)

work="$(mktemp -d)"
cp -r "$dataset" "$work/dataset"
export XDG_CONFIG_HOME="$work/config"  # keep the user's recent-folder list out of it
display=":$((90 + RANDOM % 100))"
Xvfb "$display" -screen 0 1400x900x24 -nolisten tcp &
xvfb_pid=$!
app_pid=""
cleanup() {
    [ -n "$app_pid" ] && kill "$app_pid" 2>/dev/null || true
    kill "$xvfb_pid" 2>/dev/null || true
    rm -rf "$work"
}
trap cleanup EXIT
export DISPLAY="$display"
sleep 1

"$binary" app "$work/dataset" > "$work/app.log" 2>&1 &
app_pid=$!
window="$(xdotool search --sync --name '^psvmark$' | head -n 1)"
xdotool windowmove "$window" 0 0 windowsize "$window" 1400 900
sleep 2
# Without a window manager nothing gives the window the keyboard.
xdotool windowfocus --sync "$window"
sleep 0.5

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
