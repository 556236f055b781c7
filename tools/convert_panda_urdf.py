"""Convert pybullet_data's Franka Emika Panda URDF to moim's MJCF (the arm, without its hand).

Usage (from the repo root, with the ``dev`` extra installed, which brings ``pybullet``)::

    python tools/convert_panda_urdf.py            # writes assets/panda_mjcf/
    python tools/convert_panda_urdf.py --check    # exit 1 if the committed files differ

The kinematics (joint origins, axes, limits), inertials and collision meshes are taken from
``pybullet_data/franka_panda/panda.urdf`` unchanged (``tools/urdf_arm.py`` does the
conversion); the hand and fingers are left out. What this script adds is listed in
``assets/panda_mjcf/README.md`` (keep the two in step); ``assets/panda_mjcf/robot.json`` is
written by hand. This arm exists to show that a second robot is a folder, not code.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import urdf_arm  # noqa: E402

FLANGE = (0.0, 0.0, 0.107)  # [m] the URDF's fixed panda_joint8: link7 frame -> flange

PANDA = urdf_arm.ArmSource(
    name="panda",
    folder="panda_mjcf",
    generator="tools/convert_panda_urdf.py",
    urdf="franka_panda/panda.urdf",
    base_link="panda_link0",
    joints=tuple(f"panda_joint{n}" for n in range(1, 8)),
    flange=FLANGE,
    sites={  # site name -> (body, position in that body's frame)
        "shoulder": ("link2", (0.0, 0.0, 0.0)),  # axes 1-3 meet here, 0.333 m above the base
        "elbow": ("link4", (0.0, 0.0, 0.0)),  # axis 4 (0.0825 m beside the upper arm's line)
        "wrist": ("link6", (0.0, 0.0, 0.0)),  # axes 5 and 6 meet here
        "ee": ("link7", FLANGE),  # flange centre
    },
    # Position servo gains and rotor inertia (ours; Franka publishes none): kp [N m/rad],
    # kv [N m s/rad] about critically damped with the URDF's link inertias, armature [kg m^2].
    kp=(1500.0, 1500.0, 1000.0, 1000.0, 300.0, 200.0, 100.0),
    kv=(100.0, 100.0, 60.0, 60.0, 15.0, 10.0, 6.0),
    armature=(0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05),
    # The URDF's joint efforts = Franka's datasheet maximum torques [N m]; the maximum speeds
    # (the URDF's 2.175 / 2.61 rad/s) are in robot.json.
    torque_limits=(87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0),
    capsule_radius=(0.08, 0.07, 0.07, 0.065, 0.065, 0.06, 0.05, 0.04),
    materials={"white": "0.92 0.92 0.92 1", "grey": "0.35 0.35 0.35 1"},
    link_material=("grey", "white", "white", "white", "white", "white", "white", "grey"),
    timestep=1.0 / 240.0,  # the same step as the iiwa
)


if __name__ == "__main__":
    sys.exit(urdf_arm.main(PANDA, __doc__))
