# Sourced by the screenshot scripts: copies DATASET to a temp folder (so clicks never
# change it), starts Xvfb and the app on the copy, and sizes and focuses its window.
#   start_app DATASET
# Needs: apt-get install -y xvfb imagemagick xdotool mesa-vulkan-drivers libvulkan1
# Afterwards: $work is the temp folder; everything is cleaned up on exit.

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
binary="$repo/target/release/psvmark"

start_app() {
    [ -x "$binary" ] || (cd "$repo" && cargo build --release)
    work="$(mktemp -d)"
    cp -r "$1" "$work/dataset"
    export XDG_CONFIG_HOME="$work/config"  # keep the user's settings out of it
    display=":$((90 + RANDOM % 100))"
    Xvfb "$display" -screen 0 1400x900x24 -nolisten tcp &
    xvfb_pid=$!
    app_pid=""
    trap 'cleanup_app' EXIT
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
}

cleanup_app() {
    [ -n "$app_pid" ] && kill "$app_pid" 2>/dev/null || true
    kill "$xvfb_pid" 2>/dev/null || true
    rm -rf "$work"
}
