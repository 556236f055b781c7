#!/usr/bin/env bash
# A setting on the one-motion `make train` default (BENCHMARKS.md, "Fourteen training
# motions"): train the default run (the bundled sample, 1M env steps) at seeds 0-2 with and
# without the setting, then `python -m moim.eval --no-video` each; prints ee error, MPJPE and
# joint jerk per run. ~8-12 min per run on 2 CPU cores.
#
#   bash benchmarks/sample_variants.sh [OUT] [KEY=VALUE ...]
#   (default OUT: out/sample_variants; default setting: the residual low-pass at s = 0.2)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/sample_variants}
shift || true
SETTING=("$@")
[ ${#SETTING[@]} -gt 0 ] || SETTING=(env.action.smoothing_on=residual env.action.smoothing=0.2)
SETS=()
for kv in "${SETTING[@]}"; do SETS+=(--set "$kv"); done
BIN=.venv/bin
for seed in 0 1 2; do
  for variant in default setting; do
    run=$OUT/${variant}_seed$seed
    if [ ! -f "$run/eval/metrics.json" ]; then
      rm -rf "$run"
      extra=()
      [ $variant = setting ] && extra=("${SETS[@]}")
      $BIN/python -m moim.train --quiet --out "$run/run" --set train.seed=$seed "${extra[@]}"
      $BIN/python -m moim.eval --run "$run/run" --no-video --out "$run/eval" > "$run/eval.log"
    fi
    $BIN/python - "$run" <<'PY'
import json, sys
run = sys.argv[1]
o = json.load(open(f"{run}/eval/metrics.json"))["controllers"]["policy"]["overall"]
wall = json.load(open(f"{run}/run/final.json"))["train_wall_time_s"]
print(f"{run}: ee {100 * o['delta_end_eff_m']:.2f} cm, MPJPE {100 * o['delta_mpjpe_m']:.2f} cm, "
      f"worst frame {100 * o['max_ee_error_m']:.2f} cm, jerk {o['jerk_rms_rad_s3']:.1f} rad/s^3 "
      f"(reference {o['ref_jerk_rms_rad_s3']:.1f}), training {wall:.0f} s")
PY
  done
done
