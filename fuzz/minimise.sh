#!/usr/bin/env bash
# Minimises what fuzzing found into fuzz/replay/<target>/, the committed set that
# tests/fuzz_corpora.rs replays on stable Rust: `./minimise.sh [MAX_BYTES [TARGETS...]]`.
# From fuzz/corpus/<target> (grown by run_all.sh, not committed) and the current replay
# set, it keeps inputs of at most MAX_BYTES (default 4096), then libFuzzer's merge keeps
# the fewest of them that reach every feature they reach. Prints the coverage edges kept
# against those of the whole corpus. The checkpoint target is left out: its inputs are
# whole checkpoints (5-25 KB); its seeds are replayed.
set -euo pipefail
cd "$(dirname "$0")"
max_bytes=${1:-4096}
shift $(( $# < 1 ? $# : 1 ))
cargo +nightly fuzz build
targets=${*:-$(cargo +nightly fuzz list | grep -vx checkpoint)}
edges() { grep -o 'MERGE-OUTER: [0-9]* new files with [0-9]* new features added; [0-9]* new coverage edges' | grep -o '[0-9]* new coverage' | grep -o '[0-9]*'; }
for target in $targets; do
  bin="target/x86_64-unknown-linux-gnu/release/$target"
  work=$(mktemp -d)
  mkdir -p "$work/all" "$work/small" "$work/whole" "replay/$target" "corpus/$target"
  cp -r "corpus/$target/." "replay/$target/." "$work/all/"
  find "$work/all" -type f -size -$((max_bytes + 1))c -exec cp {} "$work/small/" \;
  whole=$("$bin" -merge=1 "$work/whole" "$work/all" 2>&1 | edges)
  rm -rf "replay/$target" && mkdir -p "replay/$target"
  kept=$("$bin" -merge=1 "replay/$target" "$work/small" 2>&1 | edges)
  echo "$target: $(ls "replay/$target" | wc -l) inputs, $(cat "replay/$target"/* 2>/dev/null | wc -c) bytes, $kept of the corpus's $whole coverage edges"
  rm -rf "$work"
done
