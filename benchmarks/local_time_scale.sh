#!/usr/bin/env bash
# The local time scale beside the uniform one (BENCHMARKS.md, "Local time scale"): retarget the
# bundled sample, the BVH clip and DeepMimic dance_a onto the iiwa and the Panda both ways
# (`--set timing.local_time_scale=true` or not), then train the iiwa's policy on the sample's
# local-time reference with `make train`'s CPU default and evaluate it on the three local-time
# references (two of them unseen) beside PD replay. ~15 min on 2 CPU cores.
#
#   bash benchmarks/local_time_scale.sh [OUT]       (default OUT: out/local_time_scale)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/local_time_scale}
BIN=.venv/bin
mkdir -p "$OUT"
source benchmarks/motions.sh  # MOTIONS: sample, bvh, dance_a
for robot in iiwa14 panda; do
  for name in sample bvh dance_a; do
    for timing in uniform local; do
      local_set=false; [ "$timing" = local ] && local_set=true
      "$BIN/moim" retarget "${MOTIONS[$name]}" -o "$OUT/${name}_${robot}_${timing}.npz" \
        --robot "$robot" --set timing.local_time_scale=$local_set \
        | tee "$OUT/retarget_${name}_${robot}_${timing}.txt"
    done
  done
done
"$BIN/python" -m moim.train --reference "$OUT/sample_iiwa14_local.npz" --out "$OUT/run_iiwa14_local"
MUJOCO_GL=egl "$BIN/python" -m moim.eval --run "$OUT/run_iiwa14_local" --reference \
  "$OUT/sample_iiwa14_local.npz" "$OUT/bvh_iiwa14_local.npz" "$OUT/dance_a_iiwa14_local.npz" \
  --out "$OUT/eval_iiwa14_local"
