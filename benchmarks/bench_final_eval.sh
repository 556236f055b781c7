#!/usr/bin/env bash
# A training run's final evaluation alone (BENCHMARKS.md, "Evaluation"): copy a finished run
# without its final.json, then `moim.train --resume` it (its last checkpoint is past
# num_timesteps, so it only runs the full-clip rollouts of policy and PD replay on its training
# references), in a fresh process with an empty compilation cache. Prints the wall time, the
# peak memory and the size of what it wrote to the cache. Run it from the checkout to measure;
# run it from an older checkout (with its own .venv) for the comparison. The run's relative
# reference paths are taken from REFS_ROOT (default: this checkout).
#
#   bash benchmarks/bench_final_eval.sh RUN [OUT]   (default OUT: /tmp/bench_final_eval)
#   e.g. RUN = out/general_jitter/residual_smoothing_0.2_fourteen_motions_seed3/run
set -euo pipefail
RUN=$(realpath "$1")
OUT=$(realpath -m "${2:-/tmp/bench_final_eval}")
cd "$(dirname "$0")/.."
[ -f "$RUN/final.json" ] || { echo "$RUN: not a finished run (no final.json)" >&2; exit 2; }
rm -rf "$OUT" && mkdir -p "$OUT"
cp -r "$RUN" "$OUT/run" && rm "$OUT/run/final.json"
refs=$(.venv/bin/python -c "import json, os, sys; print(' '.join(os.path.join(sys.argv[2], e['path']) for e in json.load(open(sys.argv[1]))))" "$RUN/references.json" "${REFS_ROOT:-$PWD}")
read -r -a REFS <<< "$refs"
MOIM_JAX_CACHE="$OUT/cache" /usr/bin/time -f "%e %M" -o "$OUT/time.txt" .venv/bin/python -m moim.train \
  --quiet --out "$OUT/run" --resume --reference "${REFS[@]}" > "$OUT/train.log"
read -r wall peak_kb < "$OUT/time.txt"
echo "final evaluation of $RUN: wall ${wall} s, peak $((peak_kb / 1024)) MB," \
  "compilation cache $(du -sm "$OUT/cache" | cut -f1) MB; results: $OUT/run/final.json"
