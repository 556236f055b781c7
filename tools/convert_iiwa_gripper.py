"""Build moim's iiwa + parallel-jaw gripper MJCF (``assets/iiwa_gripper_mjcf/``).

Usage (from the repo root, with the ``dev`` extra installed, which brings ``pybullet``)::

    python tools/convert_iiwa_gripper.py            # writes assets/iiwa_gripper_mjcf/
    python tools/convert_iiwa_gripper.py --check    # exit 1 if the committed files differ

The arm is exactly the one ``tools/convert_iiwa_urdf.py`` makes from
``pybullet_data/kuka_iiwa/model.urdf`` (its ``IIWA`` description, built by
``tools/urdf_arm.py``): same bodies, joints ``joint1..7``, actuators ``actuator1..7`` and
sites. The gripper is a parallel-jaw gripper built here from primitive geoms, sized after the two-finger gripper of
``pybullet_data/kuka_iiwa/kuka_with_gripper2.sdf`` (palm box 0.05 x 0.05 m section, fingers
0.08 m long there); every choice is listed in ``assets/iiwa_gripper_mjcf/README.md``.
"""

from __future__ import annotations

import argparse
import filecmp
import json
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import urdf_arm  # noqa: E402
from convert_iiwa_urdf import FLANGE_OFFSET, IIWA  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "assets" / "iiwa_gripper_mjcf"
ARM_DIR = REPO / "assets" / "iiwa_mjcf"

# --- gripper geometry, gripper frame = the media flange (link7 + 0.045 m on z), z = approach --
PALM_HALF = (0.025, 0.05, 0.02)  # [m] palm box half sizes x, y (finger travel), z
PALM_MASS = 0.4  # [kg]
FINGER_BASE_Z = 0.04  # [m] finger bodies sit on the palm's far face
FINGER_HALF = (0.01, 0.005, 0.03)  # [m] finger box half sizes: width x, thickness y, length z
FINGER_MASS = 0.05  # [kg] each
FINGER_TRAVEL = 0.04  # [m] per finger: 0 closed (pads touch) .. 0.04 open (8 cm gap)
PAD_RADIUS = 0.005  # [m] capsule pads along x on each finger's inner face
PAD_Z = (0.035, 0.055)  # [m] pad heights in the finger frame (tip at 0.06)
GRASP_Z = FINGER_BASE_Z + 0.045  # [m] grasp site: midway between the pads, on the axis
GRIP_FORCE = 40.0  # [N] actuator force limit on the tendon; 20 N squeeze per finger
GRIP_KP = 2000.0  # [N/m] position servo stiffness on the mean finger opening
GRIP_KV = 20.0  # [N s/m]
FINGER_DAMPING = 2.0  # [N s/m] joint damping
FINGER_ARMATURE = 0.01  # [kg]

# --- contacts (explicit pairs only) ------------------------------------------------------
CONTACT = {
    "condim": "3",
    "friction": "1 1 0.005 0.0001 0.0001",  # pair friction: tangent1, tangent2, spin, roll1, roll2
    "solref": "0.01 1",  # time constant 10 ms (>= 2 x the 4 ms env step), critically damped
    "solimp": "0.95 0.99 0.001 0.5 2",
}
SOLVER = {"cone": "pyramidal", "iterations": "20", "ls_iterations": "10"}
TABLE_Z = 0.2  # [m] default table height (base frame); tasks move it with the object
TABLE_POS_XY = (0.6, 0.0)  # [m] table centre (visual extent only: the plane is infinite)
TABLE_HALF_XY = (0.35, 0.45)  # [m] drawn size of the table top
OBJECT = {"half": (0.02, 0.02, 0.025), "mass": 0.2, "pos": (0.6, 0.0, TABLE_Z + 0.025)}

GRIPPER = {
    "actuator": "gripper",
    "tendon": "gripper_opening",
    "joints": ["finger_left", "finger_right"],
    "bodies": ["gripper", "finger_left", "finger_right"],
    "finger_geoms": {
        "left": ["finger_left_pad1", "finger_left_pad2"],
        "right": ["finger_right_pad1", "finger_right_pad2"],
    },
    "palm_geom": "palm_collision",
    "grasp_site": "grasp",
    "ctrl_open_m": FINGER_TRAVEL,
    "ctrl_closed_m": 0.0,
    "ctrl_meaning": "mean finger opening from the axis [m]: 0 closed, 0.04 open (gap = 2 x ctrl)",
    "force_limit_n": GRIP_FORCE,
    "squeeze_per_finger_n": GRIP_FORCE / 2,
    "kp_n_per_m": GRIP_KP,
    "kv_n_s_per_m": GRIP_KV,
    "grasp_site_from_flange_m": GRASP_Z,
}
SCENE_NAMES = {
    "table_geom": "table",
    "object_body": "object",
    "object_geom": "object",
    "object_joint": "object_free",
}


fmt = urdf_arm.fmt


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    """SubElement with ``class_`` -> ``class``."""
    if "class_" in attrs:
        attrs["class"] = attrs.pop("class_")
    return ET.SubElement(parent, tag, **{k: str(v) for k, v in attrs.items()})


def add_gripper(link7: ET.Element) -> None:
    """Palm + two slide fingers on link7 at the flange; all collision geoms have
    contype = conaffinity = 0 (they collide only through explicit ``<pair>``s)."""
    g = _sub(link7, "body", name="gripper", pos=fmt([0, 0, FLANGE_OFFSET]))
    iz = PALM_MASS / 3 * (PALM_HALF[0] ** 2 + PALM_HALF[1] ** 2)
    ix = PALM_MASS / 3 * (PALM_HALF[1] ** 2 + PALM_HALF[2] ** 2)
    iy = PALM_MASS / 3 * (PALM_HALF[0] ** 2 + PALM_HALF[2] ** 2)
    _sub(
        g,
        "inertial",
        pos=fmt([0, 0, PALM_HALF[2]]),
        mass=fmt(PALM_MASS),
        diaginertia=fmt([ix, iy, iz]),
    )
    _sub(
        g,
        "geom",
        name="palm",
        type="box",
        size=fmt(PALM_HALF),
        pos=fmt([0, 0, PALM_HALF[2]]),
        class_="gripper_visual",
    )
    # Palm collision: a capsule along y filling the palm (capsules collide with boxes and
    # cylinders in MJX; box-cylinder does not exist there).
    _sub(
        g,
        "geom",
        name="palm_collision",
        type="capsule",
        size=fmt(PALM_HALF[2]),
        fromto=fmt(
            [
                0,
                -PALM_HALF[1] + PALM_HALF[2],
                PALM_HALF[2],
                0,
                PALM_HALF[1] - PALM_HALF[2],
                PALM_HALF[2],
            ]
        ),
        class_="gripper_collision",
    )
    _sub(
        g,
        "site",
        name="grasp",
        pos=fmt([0, 0, GRASP_Z]),
        size="0.008",
        rgba="1 0.1 0.1 0.8",
        group="4",
    )
    fx, fy, fz = FINGER_HALF
    for side, sign in (("left", 1.0), ("right", -1.0)):
        f = _sub(g, "body", name=f"finger_{side}", pos=fmt([0, 0, FINGER_BASE_Z]))
        ix = FINGER_MASS / 3 * (fy**2 + fz**2)
        iy = FINGER_MASS / 3 * (fx**2 + fz**2)
        iz = FINGER_MASS / 3 * (fx**2 + fy**2)
        _sub(
            f,
            "inertial",
            pos=fmt([0, sign * fy, fz]),
            mass=fmt(FINGER_MASS),
            diaginertia=fmt([ix, iy, iz]),
        )
        _sub(
            f,
            "joint",
            name=f"finger_{side}",
            type="slide",
            axis=fmt([0, sign, 0]),
            range=fmt([0, FINGER_TRAVEL]),
            damping=fmt(FINGER_DAMPING),
            armature=fmt(FINGER_ARMATURE),
        )
        _sub(
            f,
            "geom",
            name=f"finger_{side}_visual",
            type="box",
            size=fmt(FINGER_HALF),
            pos=fmt([0, sign * fy, fz]),
            class_="gripper_visual",
        )
        for k, z in enumerate(PAD_Z, start=1):
            _sub(
                f,
                "geom",
                name=f"finger_{side}_pad{k}",
                type="capsule",
                size=fmt(PAD_RADIUS),
                fromto=fmt([-fx, sign * PAD_RADIUS, z, fx, sign * PAD_RADIUS, z]),
                class_="gripper_collision",
            )


def gripper_defaults(root: ET.Element) -> None:
    d = root.find("default")
    v = _sub(
        _sub(d, "default", class_="gripper_visual"),
        "geom",
        contype="0",
        conaffinity="0",
        group="2",
        rgba="0.25 0.25 0.25 1",
    )
    del v
    _sub(
        _sub(d, "default", class_="gripper_collision"),
        "geom",
        contype="0",
        conaffinity="0",
        group="3",
        rgba="0.8 0.2 0.2 0.6",
        condim=CONTACT["condim"],
    )


def gripper_actuation(root: ET.Element) -> None:
    """Fixed tendon = mean finger opening; equality keeps the fingers symmetric; one
    force-limited position actuator on the tendon."""
    act = root.find("actuator")
    idx = list(root).index(act)
    tendon = ET.Element("tendon")
    fixed = _sub(tendon, "fixed", name=GRIPPER["tendon"])
    for j in GRIPPER["joints"]:
        _sub(fixed, "joint", joint=j, coef="0.5")
    eq = ET.Element("equality")
    _sub(
        eq,
        "joint",
        name="finger_coupling",
        joint1="finger_left",
        joint2="finger_right",
        polycoef="0 1 0 0 0",
        solref="0.005 1",
    )
    root.insert(idx, tendon)
    root.insert(idx + 1, eq)
    _sub(
        act,
        "position",
        name=GRIPPER["actuator"],
        tendon=GRIPPER["tendon"],
        kp=fmt(GRIP_KP),
        kv=fmt(GRIP_KV),
        ctrlrange=fmt([0, FINGER_TRAVEL]),
        forcerange=fmt([-GRIP_FORCE, GRIP_FORCE]),
    )


def robot_with_gripper(urdf: dict, *, primitive: bool) -> ET.Element:
    root = urdf_arm.robot_xml(IIWA, urdf, primitive=primitive)
    root.set("model", "iiwa14_gripper_mjx" if primitive else "iiwa14_gripper")
    opt = root.find("option")
    for flag in opt.findall("flag"):  # the MJX arm disables contacts; the grasp scene needs them
        opt.remove(flag)
    gripper_defaults(root)
    link7 = root.find(".//body[@name='link7']")
    add_gripper(link7)
    if not primitive:
        c = root.find("contact")
        _sub(c, "exclude", body1="link7", body2="gripper")
    gripper_actuation(root)
    key = root.find("keyframe/key")
    key.set("qpos", fmt(np.r_[np.zeros(7), FINGER_TRAVEL, FINGER_TRAVEL]))
    key.set("ctrl", fmt(np.r_[np.zeros(7), FINGER_TRAVEL]))
    return root


def scene(include: str) -> ET.Element:
    root = urdf_arm.scene_xml(IIWA)
    root.set("model", "iiwa14_gripper_scene")
    root.find("include").set("file", include)
    return root


def grasp_scene(include: str, *, model: str) -> ET.Element:
    """Robot + table (plane at ``TABLE_Z``, drawn as a finite top) + a free box object;
    contacts only through the listed pairs."""
    root = scene(include)
    root.set("model", model)
    opt = _sub(root, "option", **SOLVER)
    del opt
    wb = root.find("worldbody")
    _sub(
        wb,
        "geom",
        name=SCENE_NAMES["table_geom"],
        type="plane",
        pos=fmt([*TABLE_POS_XY, TABLE_Z]),
        size=fmt([*TABLE_HALF_XY, 0.01]),
        rgba="0.55 0.4 0.3 1",
        contype="0",
        conaffinity="0",
    )
    body = _sub(wb, "body", name=SCENE_NAMES["object_body"], pos=fmt(OBJECT["pos"]))
    _sub(body, "freejoint", name=SCENE_NAMES["object_joint"])
    # The robot file compiles with inertiafromgeom="false": the object's inertial is explicit
    # (solid box: I_x = m (b^2 + c^2) / 3 with half sizes a, b, c).
    a, b, c = OBJECT["half"]
    m = OBJECT["mass"]
    _sub(
        body,
        "inertial",
        pos="0 0 0",
        mass=fmt(m),
        diaginertia=fmt(
            [m * (b * b + c * c) / 3, m * (a * a + c * c) / 3, m * (a * a + b * b) / 3]
        ),
    )
    _sub(
        body,
        "geom",
        name=SCENE_NAMES["object_geom"],
        type="box",
        size=fmt(OBJECT["half"]),
        rgba="0.1 0.6 0.9 1",
        contype="0",
        conaffinity="0",
        condim=CONTACT["condim"],
    )
    c = _sub(root, "contact")
    obj, table = SCENE_NAMES["object_geom"], SCENE_NAMES["table_geom"]
    pads = GRIPPER["finger_geoms"]["left"] + GRIPPER["finger_geoms"]["right"]
    for g in [*pads, GRIPPER["palm_geom"]]:
        _sub(c, "pair", geom1=g, geom2=obj, **CONTACT)
    _sub(c, "pair", geom1=table, geom2=obj, **CONTACT)
    for g in pads:
        _sub(c, "pair", geom1=table, geom2=g, **CONTACT)
    kf = _sub(root, "keyframe")
    _sub(
        kf,
        "key",
        name="home",
        qpos=fmt(np.r_[np.zeros(7), FINGER_TRAVEL, FINGER_TRAVEL, OBJECT["pos"], [1, 0, 0, 0]]),
        ctrl=fmt(np.r_[np.zeros(7), FINGER_TRAVEL]),
    )
    return root


def robot_json() -> dict:
    base = json.loads((ARM_DIR / "robot.json").read_text())
    out = {
        "name": "iiwa14_gripper",
        "description": "KUKA LBR iiwa 14 R820 (pybullet_data/kuka_iiwa/model.urdf) with a "
        "primitive-geom parallel-jaw gripper (sized after "
        "kuka_with_gripper2.sdf)",
    }
    for k, v in base.items():
        if k not in ("name", "description"):
            out[k] = v
    out["mjcf"] = {
        "robot": "iiwa14_gripper.xml",
        "mjx": "iiwa14_gripper_mjx.xml",
        "scene": "scene.xml",
        "scene_ghost": "scene_ghost.xml",
        "grasp_scene": "grasp_scene.xml",
        "grasp_scene_mjx": "grasp_scene_mjx.xml",
    }
    out["link_bodies"] = base["link_bodies"]
    out["gripper"] = GRIPPER
    out["grasp_scene"] = {
        **SCENE_NAMES,
        "table_height_m": TABLE_Z,
        "contact": CONTACT,
        "solver": SOLVER,
    }
    return out


def write_json(obj: dict, path: Path) -> None:
    path.write_text(json.dumps(obj, indent=2) + "\n")


FILES = [
    "iiwa14_gripper.xml",
    "iiwa14_gripper_mjx.xml",
    "scene.xml",
    "scene_ghost.xml",
    "grasp_scene.xml",
    "grasp_scene_mjx.xml",
    "robot.json",
]


def generate(out: Path) -> None:
    urdf = urdf_arm.parse_urdf(IIWA)
    out.mkdir(parents=True, exist_ok=True)
    urdf_arm.copy_meshes(IIWA, urdf, out)
    hdr = (
        "Generated by tools/convert_iiwa_gripper.py from pybullet_data/kuka_iiwa/model.urdf "
        "(+ a primitive gripper); do not edit by hand."
    )
    urdf_arm.write_xml(robot_with_gripper(urdf, primitive=False), out / "iiwa14_gripper.xml", hdr)
    urdf_arm.write_xml(
        robot_with_gripper(urdf, primitive=True), out / "iiwa14_gripper_mjx.xml", hdr
    )
    urdf_arm.write_xml(scene("iiwa14_gripper.xml"), out / "scene.xml", hdr)
    ghost = urdf_arm.ghost_scene_xml(IIWA, urdf)
    ghost.set("model", "iiwa14_gripper_scene_ghost")
    urdf_arm.write_xml(ghost, out / "scene_ghost.xml", hdr)
    urdf_arm.write_xml(
        grasp_scene("iiwa14_gripper.xml", model="iiwa14_gripper_grasp"),
        out / "grasp_scene.xml",
        hdr,
    )
    urdf_arm.write_xml(
        grasp_scene("iiwa14_gripper_mjx.xml", model="iiwa14_gripper_grasp_mjx"),
        out / "grasp_scene_mjx.xml",
        hdr,
    )
    write_json(robot_json(), out / "robot.json")
    shutil.copyfile(ARM_DIR / "LICENSE", out / "LICENSE")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the committed files")
    args = ap.parse_args()
    if not args.check:
        generate(OUT)
        print(f"wrote {OUT}")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        generate(Path(tmp))
        names = [*FILES, "LICENSE", *[f"meshes/link_{n}.stl" for n in range(8)]]
        diff = [n for n in names if not filecmp.cmp(Path(tmp) / n, OUT / n, shallow=False)]
    if diff:
        print("differs from the generator:", ", ".join(diff))
        return 1
    print("assets/iiwa_gripper_mjcf matches tools/convert_iiwa_gripper.py")
    return 0


if __name__ == "__main__":
    sys.exit(main())
