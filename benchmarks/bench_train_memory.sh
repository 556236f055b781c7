#!/usr/bin/env bash
# Peak memory of a short training run on the generalisation protocol's fourteen motions
# (BENCHMARKS.md, "Evaluation"): every training program (reset, training step, evaluation
# unroll) compiled and run for 204,800 env steps, in a fresh process with an empty compilation
# cache, no final evaluation. Prints the wall time, the peak memory and the size of what it
# wrote to the cache. Needs `python benchmarks/generalisation.py prepare` first. Run it from the
# checkout to measure; run it from an older checkout (with its own .venv) for the comparison.
#
#   bash benchmarks/bench_train_memory.sh [SET] [OUT]   (default SET: fourteen, OUT: /tmp/bench_train_memory)
set -euo pipefail
SET=${1:-fourteen}
OUT=$(realpath -m "${2:-/tmp/bench_train_memory}")
cd "$(dirname "$0")/.."
read -r -a REFS <<< "$(.venv/bin/python benchmarks/generalisation.py references "$SET")"
rm -rf "$OUT" && mkdir -p "$OUT"
MOIM_JAX_CACHE="$OUT/cache" /usr/bin/time -f "%e %M" -o "$OUT/time.txt" .venv/bin/python -m moim.train \
  --quiet --out "$OUT/run" --reference "${REFS[@]}" \
  --set ppo.num_timesteps=200000 --set train.final_rollout=false > "$OUT/train.log"
read -r wall peak_kb < "$OUT/time.txt"
echo "short training on the '$SET' set: wall ${wall} s, peak $((peak_kb / 1024)) MB," \
  "compilation cache $(du -sm "$OUT/cache" | cut -f1) MB"
