#!/usr/bin/env bash
# The second arm beside the iiwa (BENCHMARKS.md, "Second arm: the Franka Panda"): retarget the
# bundled sample, the BVH clip and DeepMimic dance_a onto both arms, train each arm's policy
# on its sample reference with `make train`'s CPU default, and evaluate both on the three
# motions (two of them unseen) beside PD replay. ~30 min on 2 CPU cores.
#
#   bash benchmarks/second_arm.sh [OUT]       (default OUT: out/second_arm)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/second_arm}
BIN=.venv/bin
mkdir -p "$OUT"
source benchmarks/motions.sh  # MOTIONS: sample, bvh, dance_a
for robot in iiwa14 panda; do
  refs=()
  for name in sample bvh dance_a; do
    ref="$OUT/${name}_${robot}.npz"
    "$BIN/moim" retarget "${MOTIONS[$name]}" -o "$ref" --robot "$robot" | tee "$OUT/retarget_${name}_${robot}.txt"
    refs+=("$ref")
  done
  # the iiwa's elbow bends both ways: the same motions without branch restarts are identical
  if [ "$robot" = panda ]; then
    for name in sample bvh dance_a; do
      "$BIN/moim" retarget "${MOTIONS[$name]}" -o "$OUT/${name}_${robot}_no_restarts.npz" \
        --robot "$robot" --set ik.branch_restart_tol_m=0 | tee "$OUT/retarget_${name}_${robot}_no_restarts.txt"
    done
  fi
  "$BIN/python" -m moim.train --reference "${refs[0]}" --set env.robot="$robot" --out "$OUT/run_$robot"
  MUJOCO_GL=egl "$BIN/python" -m moim.eval --run "$OUT/run_$robot" --reference "${refs[@]}" \
    --out "$OUT/eval_$robot"
done
