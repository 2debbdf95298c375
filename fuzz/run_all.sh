#!/usr/bin/env bash
# Runs every fuzz target for SECONDS (default 600) in turn, growing fuzz/corpus/<target>
# from fuzz/seeds/<target>; logs to fuzz/logs/<target>.log and prints the runs of each.
# Needs cargo-fuzz and the nightly toolchain (docs/robustness.md).
set -euo pipefail
cd "$(dirname "$0")"
seconds=${1:-600}
mkdir -p logs
for target in $(cargo +nightly fuzz list); do
  mkdir -p "corpus/$target"
  cargo +nightly fuzz run "$target" "corpus/$target" "seeds/$target" -- \
    -max_total_time="$seconds" -rss_limit_mb=4096 -timeout=20 -print_final_stats=1 > "logs/$target.log" 2>&1 || echo "$target: stopped with a finding, see logs/$target.log and artifacts/$target/"
  runs=$(grep -o 'Done [0-9]* runs' "logs/$target.log" | tail -1 || true)
  echo "$target: ${runs:-no summary} in $seconds s"
done
