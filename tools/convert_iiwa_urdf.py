"""Convert pybullet_data's KUKA LBR iiwa URDF (the model the study simulated) to moim's MJCF.

Usage (from the repo root, with the ``dev`` extra installed, which brings ``pybullet``)::

    python tools/convert_iiwa_urdf.py            # writes assets/iiwa_mjcf/
    python tools/convert_iiwa_urdf.py --check    # exit 1 if the committed files differ

The kinematics (joint origins, axes, limits), inertials and meshes are taken from
``pybullet_data/kuka_iiwa/model.urdf`` unchanged (``tools/urdf_arm.py`` does the conversion).
What this script adds is listed in ``assets/iiwa_mjcf/README.md`` (keep the two in step);
``assets/iiwa_mjcf/robot.json`` is written by hand.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import urdf_arm  # noqa: E402

FLANGE_OFFSET = 0.045  # [m] link_7 frame -> media flange along its z: 0.081 + 0.045 = 0.126

IIWA = urdf_arm.ArmSource(
    name="iiwa14",
    folder="iiwa_mjcf",
    generator="tools/convert_iiwa_urdf.py",
    urdf="kuka_iiwa/model.urdf",
    base_link="lbr_iiwa_link_0",
    joints=tuple(f"lbr_iiwa_joint_{n}" for n in range(1, 8)),
    flange=(0.0, 0.0, FLANGE_OFFSET),
    sites={  # site name -> (body, position in that body's frame)
        "shoulder": ("link2", (0.0, 0.0, 0.0)),  # axes 1-3 intersect here (0.36 m above base)
        "elbow": ("link4", (0.0, 0.0, 0.0)),  # axis 4
        "wrist": ("link6", (0.0, 0.0, 0.0)),  # axes 5-7 intersect here
        "ee": ("link7", (0.0, 0.0, FLANGE_OFFSET)),  # media flange centre
    },
    # Position servo gains (ours; the data sheet gives none): stiff enough that the arm
    # holds a pose against gravity within ~1 mrad, critically damped-ish with the reflected
    # rotor inertia ("armature"). kp [N m/rad], kv [N m s/rad], armature [kg m^2] (URDF: none).
    kp=(2000.0, 2000.0, 1500.0, 1500.0, 600.0, 300.0, 150.0),
    kv=(150.0, 150.0, 100.0, 100.0, 30.0, 15.0, 8.0),
    armature=(0.15, 0.15, 0.1, 0.1, 0.05, 0.03, 0.03),
    # KUKA LBR iiwa 14 R820 data sheet (KUKA Roboter GmbH, "LBR iiwa 7 R800, LBR iiwa 14 R820
    # Specification", Spez LBR iiwa V7): maximum torque per axis [N m]; the maximum speeds
    # (85, 85, 100, 75, 130, 135, 135 deg/s) are in robot.json.
    torque_limits=(320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0),
    # Primitive stand-ins for the meshes in the MJX model: capsules from each body origin
    # to the next joint, radius by link (visual only: contype = conaffinity = 0).
    capsule_radius=(0.09, 0.08, 0.075, 0.075, 0.065, 0.06, 0.05, 0.04),
    materials={"orange": "1.0 0.423529411765 0.0392156862745 1", "grey": "0.35 0.35 0.35 1"},
    link_material=("grey", "grey", "orange", "grey", "orange", "grey", "orange", "grey"),
    timestep=1.0 / 240.0,  # the study's PyBullet step
)


if __name__ == "__main__":
    sys.exit(urdf_arm.main(IIWA, __doc__))
