#!/usr/bin/env bash
# Jitter of the generalisation protocol's policy (BENCHMARKS.md, "Jitter of the general
# policy"): train the protocol's run (sample + DeepMimic dance_a + dance_b, 2M env steps, the
# CPU defaults) once per variant below, then evaluate each on the six unseen motions and on
# its training motions: end-effector error, MPJPE and joint jerk (`jerk_rms_rad_s3`,
# `jitter_ratio`). ~15 min per variant on 2 CPU cores (the 4M-step ones ~20-25 min, 6M ~35 min).
#
#   bash benchmarks/general_jitter.sh [OUT] [VARIANT ...]    (default OUT: out/general_jitter)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/general_jitter}
shift || true
BIN=.venv/bin
# a Gaussian policy that starts as the replay with little exploration noise (std 0.1)
GAUSS="ppo.network.distribution=normal ppo.network.init_noise_std=0.1 ppo.network.mean_init_std=0.001"
# the low-pass on the policy's residual alone, at s = 0.2
RESIDUAL_02="env.action.smoothing_on=residual env.action.smoothing=0.2"
declare -A VARIANTS=(
  [default]=""
  [action_rate_sigma_0.1]="env.reward.sigmas.action_rate=0.1"
  [smoothing_0.3]="env.action.smoothing=0.3"
  [joint_acc_0.3]="env.reward.scales.joint_acc=0.3"
  [joint_acc_1.0]="env.reward.scales.joint_acc=1.0"
  [normal_std_0.1]="$GAUSS"
  [normal_std_0.3]="ppo.network.distribution=normal ppo.network.init_noise_std=0.3 ppo.network.mean_init_std=0.001"
  [normal_std_0.1_4M]="$GAUSS ppo.num_timesteps=4000000"
  [normal_std_0.1_joint_acc_0.3_4M]="$GAUSS env.reward.scales.joint_acc=0.3 ppo.num_timesteps=4000000"
  [normal_std_0.1_joint_acc_0.3_6M]="$GAUSS env.reward.scales.joint_acc=0.3 ppo.num_timesteps=6000000"
  [normal_std_0.1_joint_acc_0.3_lr_1e-4_4M]="$GAUSS env.reward.scales.joint_acc=0.3 ppo.learning_rate=0.0001 ppo.num_timesteps=4000000"
  # the learning rate lowered to 1e-4 for the segments from 2,048,000 (or 1,024,000) env steps on
  [normal_std_0.1_joint_acc_0.3_late_lr_1e-4_4M]="$GAUSS env.reward.scales.joint_acc=0.3 ppo.late_learning_rate=0.0001 ppo.late_learning_rate_from=2000000 ppo.num_timesteps=4000000"
  [late_lr_1e-4]="ppo.late_learning_rate=0.0001 ppo.late_learning_rate_from=1000000"
  [more_motions]=""
  [normal_std_0.1_joint_acc_0.3_more_motions_4M]="$GAUSS env.reward.scales.joint_acc=0.3 ppo.num_timesteps=4000000"
  [smoothing_0.3_more_motions]="env.action.smoothing=0.3"
  # the low-pass on the residual alone (the reference reaches the servos without lag)
  [residual_smoothing_more_motions]="env.action.smoothing_on=residual"
  [residual_smoothing_0.3_more_motions]="env.action.smoothing_on=residual env.action.smoothing=0.3"
  [residual_smoothing_0.2_more_motions]="$RESIDUAL_02"
  # twice the env steps: does the accuracy the strong filter costs come back with training?
  [residual_smoothing_0.2_more_motions_4M]="$RESIDUAL_02 ppo.num_timesteps=4000000"
  [fourteen_motions]=""
  [residual_smoothing_0.2_fourteen_motions]="$RESIDUAL_02"
  # and the joint-acceleration term: does it keep the chatter away at every seed?
  [residual_smoothing_0.2_joint_acc_0.3_fourteen_motions]="$RESIDUAL_02 env.reward.scales.joint_acc=0.3"
  # smaller weights (0.1, 0.2): does one remove the chatter at less cost in accuracy?
  [residual_smoothing_0.2_joint_acc_0.1_fourteen_motions]="$RESIDUAL_02 env.reward.scales.joint_acc=0.1"
  [residual_smoothing_0.2_joint_acc_0.2_fourteen_motions]="$RESIDUAL_02 env.reward.scales.joint_acc=0.2"
)
# VARIANT_seedN is VARIANT trained with train.seed=N. Variants named *more_motions* train on
# the protocol's eight motions (the three and DeepMimic punch, kick, run, spin, spinkick; none
# of them unseen) instead of its three, *fourteen_motions* on its fourteen (the eight and DeepMimic backflip, cartwheel, crawl, getup_facedown,
# getup_faceup, roll)
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(default action_rate_sigma_0.1 smoothing_0.3 joint_acc_0.3 joint_acc_1.0
  normal_std_0.1 normal_std_0.3 normal_std_0.1_4M normal_std_0.1_joint_acc_0.3_4M
  normal_std_0.1_joint_acc_0.3_6M normal_std_0.1_joint_acc_0.3_lr_1e-4_4M
  normal_std_0.1_joint_acc_0.3_late_lr_1e-4_4M late_lr_1e-4 more_motions
  normal_std_0.1_joint_acc_0.3_more_motions_4M smoothing_0.3_more_motions residual_smoothing_more_motions
  residual_smoothing_more_motions_seed1 residual_smoothing_0.3_more_motions
  residual_smoothing_0.3_more_motions_seed1 residual_smoothing_0.3_more_motions_seed2
  residual_smoothing_0.2_more_motions residual_smoothing_0.2_more_motions_seed1
  residual_smoothing_0.2_more_motions_seed2 residual_smoothing_0.2_more_motions_seed3
  residual_smoothing_0.2_more_motions_4M more_motions_seed3 more_motions_seed4
  residual_smoothing_0.2_more_motions_seed4 fourteen_motions
  residual_smoothing_0.2_fourteen_motions residual_smoothing_0.2_fourteen_motions_seed1
  residual_smoothing_0.2_fourteen_motions_seed2 residual_smoothing_0.2_fourteen_motions_seed3
  residual_smoothing_0.2_fourteen_motions_seed4 fourteen_motions_seed1 fourteen_motions_seed2
  residual_smoothing_0.2_joint_acc_0.3_fourteen_motions_seed4
  residual_smoothing_0.2_joint_acc_0.3_fourteen_motions
  residual_smoothing_0.2_joint_acc_0.3_fourteen_motions_seed1
  residual_smoothing_0.2_joint_acc_0.3_fourteen_motions_seed2
  residual_smoothing_0.2_joint_acc_0.3_fourteen_motions_seed3
  residual_smoothing_0.2_joint_acc_0.1_fourteen_motions_seed4
  residual_smoothing_0.2_joint_acc_0.1_fourteen_motions
  residual_smoothing_0.2_joint_acc_0.2_fourteen_motions_seed4
  residual_smoothing_0.2_joint_acc_0.2_fourteen_motions)
# the protocol's reference files of a set of motions (made when missing)
refs() { "$BIN/python" benchmarks/generalisation.py references "$1" | tail -n 1; }
unseen_refs=$(refs unseen)  # (an assignment, so that set -e stops on a failed prepare)
read -r -a UNSEEN <<< "$unseen_refs"
# the --set values of a variant name (VARIANT or VARIANT_seedN); fails for an unknown one
variant_sets() {
  local base=$1 seed=""
  if [[ $base =~ ^(.+)_seed([0-9]+)$ ]]; then
    base=${BASH_REMATCH[1]} seed="train.seed=${BASH_REMATCH[2]}"
  fi
  [ -n "${VARIANTS[$base]+set}" ] && echo "${VARIANTS[$base]} $seed"
}
for name in "${names[@]}"; do
  spec=$(variant_sets "$name") || { echo "unknown variant $name" >&2; exit 2; }
  sets=()
  for kv in $spec; do sets+=(--set "$kv"); done
  motions=three
  [[ $name == *more_motions* ]] && motions=eight
  [[ $name == *fourteen_motions* ]] && motions=fourteen
  train_refs=$(refs "$motions")
  read -r -a trained <<< "$train_refs"
  run="$OUT/$name/run"
  [ -f "$run/final.json" ] || "$BIN/python" -m moim.train --quiet --out "$run" \
    --reference "${trained[@]}" --set ppo.num_timesteps=2000000 "${sets[@]}"
  "$BIN/python" -m moim.eval --run "$run" --reference "${UNSEEN[@]}" --no-video \
    --out "$OUT/$name/unseen" >/dev/null
  "$BIN/python" -m moim.eval --run "$run" --reference "${trained[@]}" --no-video \
    --out "$OUT/$name/train" >/dev/null
done
"$BIN/python" - "$OUT" "${names[@]}" <<'EOF'
import json, sys
out, names = sys.argv[1], sys.argv[2:]
print("| variant | unseen ee [cm] (MPJPE) | unseen max ee [cm] | unseen jerk [rad/s^3] (ratio) "
      "| training ee [cm] | training jerk (ratio) |")
print("|---|---|---|---|---|---|")
for n in names:
    u, t = (json.load(open(f"{out}/{n}/{s}/metrics.json"))["controllers"]["policy"]["overall"]
            for s in ("unseen", "train"))
    print(f"| {n} | {100 * u['delta_end_eff_m']:.2f} ({100 * u['delta_mpjpe_m']:.2f}) "
          f"| {100 * u['max_ee_error_m']:.2f} | {u['jerk_rms_rad_s3']:.0f} ({u['jitter_ratio']:.1f}) "
          f"| {100 * t['delta_end_eff_m']:.2f} | {t['jerk_rms_rad_s3']:.0f} ({t['jitter_ratio']:.1f}) |")
EOF
