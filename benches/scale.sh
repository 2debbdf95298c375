#!/usr/bin/env bash
# Peak memory (max RSS, from GNU time) and wall time of `report` and `eval` over 1 000 and
# 10 000 generated images, to show memory stays flat in the number of images
# (docs/robustness.md). eval runs a tiny model: the model's own memory does not grow with
# the images, the pipeline around it is what is measured.
# Usage: benches/scale.sh [WORK_DIR]   (needs target/release/psvmark and /usr/bin/time)
set -euo pipefail
psvmark=${PSVMARK:-$(dirname "$0")/../target/release/psvmark}
work=${1:-/tmp/psvmark-scale}
mkdir -p "$work"
[ -d "$work/n10000" ] || "$psvmark" synth --out "$work/n10000" --count 10000 --size 256 --seed 3 >/dev/null
if [ ! -d "$work/n1000" ]; then
  for sub in images labels masks; do
    mkdir -p "$work/n1000/$sub"
    files=("$work/n10000/$sub"/*)
    for f in "${files[@]:0:1000}"; do ln "$f" "$work/n1000/$sub/"; done
  done
fi
if [ ! -f "$work/tiny.safetensors" ]; then
  echo '{"arch":"vh-hfcn","vh_kernel":3,"vh_combine":"sum","channels":[2,2,4,4,4],"input_scale":1.0,"num_classes":6}' > "$work/tiny.json"
  "$psvmark" train --data "$work/n1000" --config "$work/tiny.json" --out "$work/tiny-run" --epochs 1 --batch 2 --crop 128 --max-steps 2 >/dev/null
  cp "$work/tiny-run/last.safetensors" "$work/tiny.safetensors"
fi
for n in 1000 10000; do
  /usr/bin/time -f "report, $n images: peak RSS %M KB, %e s" "$psvmark" report --labels "$work/n$n" --pred "$work/n$n/masks" --out "$work/report-$n.json" >/dev/null
  /usr/bin/time -f "eval (tiny model), $n images: peak RSS %M KB, %e s" "$psvmark" eval --model "$work/tiny.safetensors" --data "$work/n$n" --split all --out "$work/eval-$n.json" >/dev/null
done
