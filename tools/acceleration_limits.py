"""The iiwa's joint acceleration limits in ``assets/iiwa_mjcf/robot.json``, derived from its model.

KUKA publishes speed and torque limits for the LBR iiwa 14 R820 but no acceleration limits.
This script derives them from the model the study simulated: per joint, the acceleration its
rated torque gives against the largest inertia it sees, after holding the largest gravity
torque, ``(torque_limit - max gravity torque) / max M_jj`` (the mass-matrix diagonal, armature
included, over random poses inside the joint limits), halved. Half is the ratio of Franka's
published Panda acceleration limits to the same bound computed on moim's Panda model (0.2-0.6,
0.5 on the shoulder joints that dominate arm motion).

    python tools/acceleration_limits.py            # print the bound for every robot
    python tools/acceleration_limits.py --check    # the iiwa's robot.json holds the rounded values
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from moim.robots import get_robot  # noqa: E402

POSES = 20_000
SHARE = 0.5  # of the torque bound (Franka's Panda limits over the same bound on the Panda)


def torque_bound(name: str, poses: int = POSES, seed: int = 0) -> np.ndarray:
    """(J,) ``(torque limit - max |gravity torque|) / max M_jj`` [rad/s^2] of robot ``name``."""
    spec = get_robot(name)
    model = spec.load_model("robot")
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    lo, hi = spec.joint_limits[:, 0], spec.joint_limits[:, 1]
    inertia = np.zeros(model.nv)
    gravity = np.zeros(model.nv)
    full = np.zeros((model.nv, model.nv))
    for _ in range(poses):
        data.qpos[:] = rng.uniform(lo, hi)
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        inertia = np.maximum(inertia, np.diag(full))
        gravity = np.maximum(gravity, np.abs(data.qfrc_bias))
    return (spec.torque_limits - gravity) / inertia


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the iiwa's robot.json")
    args = ap.parse_args()
    iiwa = np.round(SHARE * torque_bound("iiwa14"))
    if args.check:
        have = get_robot("iiwa14").acceleration_limits
        if have is None or not np.allclose(have, iiwa, atol=1.0):
            print(f"robot.json: {have}, derived: {iiwa.tolist()}")
            return 1
        print("iiwa14 acceleration limits match the derivation")
        return 0
    for name in ("iiwa14", "panda"):
        bound = torque_bound(name)
        print(f"{name}: torque bound {np.round(bound, 1).tolist()} rad/s^2")
        published = get_robot(name).acceleration_limits
        if published is not None:
            print(
                f"  robot.json {published.tolist()} = {np.round(published / bound, 2).tolist()} x"
            )
    print(f"iiwa14 limits ({SHARE} x bound): {iiwa.tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
