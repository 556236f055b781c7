# The three motions the arm-comparison benchmark retargets (sourced by second_arm.sh):
# the bundled video sample, the BVH clip and DeepMimic dance_a.
declare -A MOTIONS=(
  [sample]=data/samples/seed/sample_video_h36m17_3d.npz
  [bvh]=data/samples/mocap/xia_neutral_16_000.bvh
  [dance_a]=data/samples/deepmimic/humanoid3d_dance_a.txt
)
