#!/usr/bin/env bash
# Runs every fuzz target (or the TARGETS named) for SECONDS (default 600), PARALLEL at a
# time (default 1): `./run_all.sh [SECONDS [PARALLEL [TARGETS...]]]`, growing
# fuzz/corpus/<target> from fuzz/seeds, replay and regressions/<target>; logs to
# fuzz/logs/<target>.log and prints the runs of each. Needs cargo-fuzz and the nightly
# toolchain (docs/robustness.md).
#
# It builds once and runs copies of the built binaries: `cargo fuzz run` would rebuild the
# library whenever a source file changed during a long run, and fuzz the new code unbuilt.
set -euo pipefail
cd "$(dirname "$0")"
seconds=${1:-600}
parallel=${2:-1}
shift $(( $# < 2 ? $# : 2 ))
cargo +nightly fuzz build
bin=$(mktemp -d)
trap 'rm -rf "$bin"' EXIT
targets=${*:-$(cargo +nightly fuzz list)}
for target in $targets; do
  cp "target/x86_64-unknown-linux-gnu/release/$target" "$bin/"
done
mkdir -p logs

fuzz_one() {
  local target=$1
  mkdir -p "corpus/$target" "artifacts/$target"
  local inputs=("corpus/$target" "seeds/$target")
  for more in replay regressions; do
    [ -d "$more/$target" ] && inputs+=("$more/$target")
  done
  "$bin/$target" "${inputs[@]}" -artifact_prefix="artifacts/$target/" \
    -max_total_time="$seconds" -rss_limit_mb=4096 -timeout=20 -print_final_stats=1 > "logs/$target.log" 2>&1 \
    || echo "$target: stopped with a finding, see logs/$target.log and artifacts/$target/"
  local runs
  runs=$(grep -o 'Done [0-9]* runs' "logs/$target.log" | tail -1 || true)
  echo "$target: ${runs:-no summary} in $seconds s"
}

running=0
for target in $targets; do
  fuzz_one "$target" &
  running=$((running + 1))
  if [ "$running" -ge "$parallel" ]; then
    wait -n
    running=$((running - 1))
  fi
done
wait
