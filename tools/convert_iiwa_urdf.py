"""Convert pybullet_data's KUKA LBR iiwa URDF (the model the study simulated) to moim's MJCF.

Usage (from the repo root, with the ``dev`` extra installed, which brings ``pybullet``)::

    python tools/convert_iiwa_urdf.py            # writes assets/iiwa_mjcf/
    python tools/convert_iiwa_urdf.py --check    # exit 1 if the committed files differ

The kinematics (joint origins, axes, limits), inertials and meshes are taken from
``pybullet_data/kuka_iiwa/model.urdf`` unchanged. What this script adds or changes is
listed in ``assets/iiwa_mjcf/README.md`` (keep the two in step).
"""

from __future__ import annotations

import argparse
import filecmp
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "assets" / "iiwa_mjcf"

# KUKA LBR iiwa 14 R820 data sheet (KUKA Roboter GmbH, "LBR iiwa 7 R800, LBR iiwa 14 R820
# Specification", Spez LBR iiwa V7): maximum torque per axis [N m] and maximum speed [deg/s].
TORQUE_LIMITS_NM = [320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0]
VELOCITY_LIMITS_DEG_S = [85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0]
# Position servo gains (ours; the data sheet gives none): stiff enough that the arm
# holds a pose against gravity within ~1 mrad, critically damped-ish with the reflected
# rotor inertia ("armature") below. kp [N m/rad], kv [N m s/rad].
KP = [2000.0, 2000.0, 1500.0, 1500.0, 600.0, 300.0, 150.0]
KV = [150.0, 150.0, 100.0, 100.0, 30.0, 15.0, 8.0]
ARMATURE = [0.15, 0.15, 0.1, 0.1, 0.05, 0.03, 0.03]  # [kg m^2], ours (URDF has none)
FLANGE_OFFSET = 0.045  # [m] link_7 frame -> media flange along its z: 0.081 + 0.045 = 0.126
TIMESTEP = 1.0 / 240.0  # the study's PyBullet step

SITES = {  # site name -> (body, position in that body's frame)
    "shoulder": ("link2", (0.0, 0.0, 0.0)),  # axes 1-3 intersect here (0.36 m above base)
    "elbow": ("link4", (0.0, 0.0, 0.0)),  # axis 4
    "wrist": ("link6", (0.0, 0.0, 0.0)),  # axes 5-7 intersect here
    "ee": ("link7", (0.0, 0.0, FLANGE_OFFSET)),  # media flange centre
}
# Primitive stand-ins for the meshes in the MJX model: capsules from each body origin
# to the next joint, radius by link (visual only: contype = conaffinity = 0).
CAPSULE_RADIUS = [0.09, 0.08, 0.075, 0.075, 0.065, 0.06, 0.05, 0.04]


def fmt(v) -> str:
    return " ".join(f"{x:.12g}" for x in np.asarray(v, float).ravel())


def parse_urdf(path: Path) -> dict:
    root = ET.parse(path).getroot()
    links = {}
    for link in root.findall("link"):
        inert = link.find("inertial")
        mesh_vis = link.find("visual/geometry/mesh")
        mesh_col = link.find("collision/geometry/mesh")
        entry = {"name": link.get("name")}
        if inert is not None:
            o = inert.find("origin")
            i = inert.find("inertia")
            entry["mass"] = float(inert.find("mass").get("value"))
            entry["com"] = [float(x) for x in o.get("xyz").split()]
            entry["diag"] = [float(i.get(k)) for k in ("ixx", "iyy", "izz")]
            assert all(float(i.get(k)) == 0 for k in ("ixy", "ixz", "iyz"))
        entry["visual"] = mesh_vis.get("filename") if mesh_vis is not None else None
        entry["collision"] = mesh_col.get("filename") if mesh_col is not None else None
        links[entry["name"]] = entry
    joints = []
    for j in root.findall("joint"):
        o = j.find("origin")
        lim = j.find("limit")
        dyn = j.find("dynamics")
        joints.append(
            {
                "name": j.get("name"),
                "parent": j.find("parent").get("link"),
                "child": j.find("child").get("link"),
                "xyz": [float(x) for x in o.get("xyz").split()],
                "rpy": [float(x) for x in o.get("rpy").split()],
                "axis": [float(x) for x in j.find("axis").get("xyz").split()],
                "range": [float(lim.get("lower")), float(lim.get("upper"))],
                "damping": float(dyn.get("damping")) if dyn is not None else 0.0,
            }
        )
    return {"links": links, "joints": joints}


def quat_wxyz(rpy) -> list[float]:
    # URDF rpy = fixed-axis roll (x), pitch (y), yaw (z): R = Rz(yaw) Ry(pitch) Rx(roll)
    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    q = np.array([w, x, y, z])
    q[np.abs(q) < 1e-12] = 0.0
    return (q / np.linalg.norm(q)).tolist()


def add_inertial(body: ET.Element, link: dict) -> None:
    ET.SubElement(
        body,
        "inertial",
        pos=fmt(link["com"]),
        mass=fmt(link["mass"]),
        diaginertia=fmt(link["diag"]),
    )


def build_chain(parent: ET.Element, urdf: dict, *, prefix: str, kind: str) -> None:
    """Append base + 7 links under ``parent``.

    kind: "mesh" (visual + collision meshes), "ghost" (translucent visual meshes only),
    "primitive" (visual capsules only, for MJX).
    """
    links, joints = urdf["links"], urdf["joints"]
    base = ET.SubElement(parent, "body", name=f"{prefix}base")
    base_link = links["lbr_iiwa_link_0"]
    # link_0 has mass 0 in the URDF (a fixed base): no inertial, welded to the world.
    add_geoms(base, base_link, 0, joints[0]["xyz"], prefix=prefix, kind=kind)
    body = base
    for k, j in enumerate(joints):
        n = k + 1
        child = ET.SubElement(
            body, "body", name=f"{prefix}link{n}", pos=fmt(j["xyz"]), quat=fmt(quat_wxyz(j["rpy"]))
        )
        link = links[j["child"]]
        if kind == "ghost":
            ET.SubElement(child, "inertial", pos="0 0 0", mass="0.01", diaginertia="1e-5 1e-5 1e-5")
        else:
            add_inertial(child, link)
        jattrs = {"name": f"{prefix}joint{n}", "axis": fmt(j["axis"]), "range": fmt(j["range"])}
        if kind != "ghost":
            jattrs.update(damping=fmt(j["damping"]), armature=fmt(ARMATURE[k]))
        ET.SubElement(child, "joint", **jattrs)
        nxt = joints[k + 1]["xyz"] if k + 1 < len(joints) else [0.0, 0.0, FLANGE_OFFSET]
        add_geoms(child, link, n, nxt, prefix=prefix, kind=kind)
        rgba = "0.2 0.4 1 0.5" if kind == "ghost" else "0.1 0.8 0.1 0.6"
        for site, (sbody, spos) in SITES.items():
            if sbody == f"link{n}":
                ET.SubElement(
                    child,
                    "site",
                    name=f"{prefix}{site}",
                    pos=fmt(spos),
                    size="0.012",
                    rgba=rgba,
                    group="4",
                )
        body = child


def add_geoms(body: ET.Element, link: dict, n: int, next_origin, *, prefix: str, kind: str) -> None:
    mesh = f"link_{n}"
    if kind == "mesh":
        ET.SubElement(
            body,
            "geom",
            name=f"{prefix}link{n}_visual",
            mesh=f"{mesh}_visual",
            **{"class": "visual"},
            material="orange" if n in (2, 4, 6) else "grey",
        )
        ET.SubElement(
            body,
            "geom",
            name=f"{prefix}link{n}_collision",
            mesh=f"{mesh}_collision",
            **{"class": "collision"},
        )
    elif kind == "ghost":
        ET.SubElement(
            body,
            "geom",
            name=f"{prefix}link{n}_visual",
            mesh=f"{mesh}_visual",
            **{"class": "ghost"},
        )
    else:  # primitive capsule from this body origin to the next joint origin
        a = np.zeros(3)
        b = np.asarray(next_origin, float)
        if np.linalg.norm(b - a) < 1e-6:
            ET.SubElement(
                body, "geom", type="sphere", size=fmt(CAPSULE_RADIUS[n]), **{"class": "primitive"}
            )
        else:
            ET.SubElement(
                body,
                "geom",
                type="capsule",
                size=fmt(CAPSULE_RADIUS[n]),
                fromto=fmt(np.concatenate([a, b])),
                **{"class": "primitive"},
            )


def defaults(root: ET.Element) -> None:
    d = ET.SubElement(root, "default")
    ET.SubElement(
        ET.SubElement(d, "default", **{"class": "visual"}),
        "geom",
        type="mesh",
        contype="0",
        conaffinity="0",
        group="2",
    )
    ET.SubElement(
        ET.SubElement(d, "default", **{"class": "collision"}),
        "geom",
        type="mesh",
        group="3",
        rgba="0.5 0.5 0.5 0.3",
    )
    ET.SubElement(
        ET.SubElement(d, "default", **{"class": "ghost"}),
        "geom",
        type="mesh",
        contype="0",
        conaffinity="0",
        group="1",
        rgba="0.3 0.6 1.0 0.35",
    )
    ET.SubElement(
        ET.SubElement(d, "default", **{"class": "primitive"}),
        "geom",
        contype="0",
        conaffinity="0",
        group="2",
        rgba="1 0.42 0.04 1",
    )


def assets(root: ET.Element, meshdir_rel: str, *, collision: bool) -> None:
    a = ET.SubElement(root, "asset")
    ET.SubElement(a, "material", name="orange", rgba="1.0 0.423529411765 0.0392156862745 1")
    ET.SubElement(a, "material", name="grey", rgba="0.35 0.35 0.35 1")
    for n in range(8):
        ET.SubElement(a, "mesh", name=f"link_{n}_visual", file=f"link_{n}.stl")
        if collision:
            ET.SubElement(a, "mesh", name=f"link_{n}_collision", file=f"link_{n}.stl")


def actuators(root: ET.Element, prefix: str = "") -> None:
    act = ET.SubElement(root, "actuator")
    for k in range(7):
        n = k + 1
        lo, hi = URDF_RANGES[k]
        ET.SubElement(
            act,
            "position",
            name=f"{prefix}actuator{n}",
            joint=f"{prefix}joint{n}",
            kp=fmt(KP[k]),
            kv=fmt(KV[k]),
            ctrlrange=f"{lo:.12g} {hi:.12g}",
            forcerange=f"{-TORQUE_LIMITS_NM[k]:.12g} {TORQUE_LIMITS_NM[k]:.12g}",
        )


URDF_RANGES: list[list[float]] = []


def robot_xml(urdf: dict, *, primitive: bool) -> ET.Element:
    name = "iiwa14_mjx" if primitive else "iiwa14"
    root = ET.Element("mujoco", model=name)
    ET.SubElement(
        root,
        "compiler",
        angle="radian",
        meshdir="meshes",
        autolimits="true",
        inertiafromgeom="false",
    )
    opt = ET.SubElement(root, "option", timestep=f"{TIMESTEP:.12g}", integrator="implicitfast")
    if primitive:
        ET.SubElement(opt, "flag", contact="disable")
    defaults(root)
    if not primitive:
        assets(root, "meshes", collision=True)
    else:
        a = ET.SubElement(root, "asset")
        ET.SubElement(a, "material", name="grey", rgba="0.35 0.35 0.35 1")
    wb = ET.SubElement(root, "worldbody")
    build_chain(wb, urdf, prefix="", kind="primitive" if primitive else "mesh")
    if not primitive:
        c = ET.SubElement(root, "contact")
        for n in range(7):
            parent = "base" if n == 0 else f"link{n}"
            ET.SubElement(c, "exclude", body1=parent, body2=f"link{n + 1}")
    actuators(root)
    kf = ET.SubElement(root, "keyframe")
    ET.SubElement(kf, "key", name="zero", qpos=fmt(np.zeros(7)), ctrl=fmt(np.zeros(7)))
    return root


def scene_xml() -> ET.Element:
    root = ET.Element("mujoco", model="iiwa14_scene")
    ET.SubElement(root, "include", file="iiwa14.xml")
    ET.SubElement(root, "statistic", center="0.3 0 0.6", extent="1.4")
    vis = ET.SubElement(root, "visual")
    ET.SubElement(vis, "headlight", diffuse="0.6 0.6 0.6", ambient="0.3 0.3 0.3", specular="0 0 0")
    ET.SubElement(vis, "global", azimuth="150", elevation="-20", offwidth="1280", offheight="720")
    a = ET.SubElement(root, "asset")
    ET.SubElement(
        a,
        "texture",
        type="skybox",
        builtin="gradient",
        rgb1="0.3 0.5 0.7",
        rgb2="0 0 0",
        width="512",
        height="3072",
    )
    ET.SubElement(
        a,
        "texture",
        type="2d",
        name="groundplane",
        builtin="checker",
        mark="edge",
        rgb1="0.2 0.3 0.4",
        rgb2="0.1 0.2 0.3",
        markrgb="0.8 0.8 0.8",
        width="300",
        height="300",
    )
    ET.SubElement(
        a,
        "material",
        name="groundplane",
        texture="groundplane",
        texuniform="true",
        texrepeat="5 5",
        reflectance="0.2",
    )
    wb = ET.SubElement(root, "worldbody")
    ET.SubElement(wb, "light", pos="0 0 3", dir="0 0 -1", directional="true")
    ET.SubElement(wb, "geom", name="floor", size="0 0 0.05", type="plane", material="groundplane")
    ET.SubElement(
        wb, "camera", name="front", pos="2.4 -1.6 1.5", xyaxes="0.55 0.83 0 -0.3 0.2 0.93"
    )
    ET.SubElement(wb, "camera", name="side", pos="0.2 -2.6 0.9", xyaxes="1 0 0 0 0.15 1")
    return root


def ghost_scene_xml(urdf: dict) -> ET.Element:
    """scene.xml + a translucent, collision-free, unactuated copy of the arm (``ghost_*``)."""
    root = ET.Element("mujoco", model="iiwa14_scene_ghost")
    ET.SubElement(root, "include", file="scene.xml")
    wb = ET.SubElement(root, "worldbody")
    build_chain(wb, urdf, prefix="ghost_", kind="ghost")
    return root


def write_xml(root: ET.Element, path: Path, header: str) -> None:
    ET.indent(root, space="  ")
    text = ET.tostring(root, encoding="unicode")
    path.write_text(f"<!-- {header} -->\n{text}\n")


def generate(out: Path) -> None:
    import pybullet_data

    src = Path(pybullet_data.getDataPath()) / "kuka_iiwa"
    urdf = parse_urdf(src / "model.urdf")
    URDF_RANGES[:] = [j["range"] for j in urdf["joints"]]
    out.mkdir(parents=True, exist_ok=True)
    (out / "meshes").mkdir(exist_ok=True)
    for n in range(8):
        shutil.copyfile(src / "meshes" / f"link_{n}.stl", out / "meshes" / f"link_{n}.stl")
    hdr = "Generated by tools/convert_iiwa_urdf.py from pybullet_data/kuka_iiwa/model.urdf; do not edit by hand."
    write_xml(robot_xml(urdf, primitive=False), out / "iiwa14.xml", hdr)
    write_xml(robot_xml(urdf, primitive=True), out / "iiwa14_mjx.xml", hdr)
    write_xml(scene_xml(), out / "scene.xml", hdr)
    write_xml(ghost_scene_xml(urdf), out / "scene_ghost.xml", hdr)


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
        names = ["iiwa14.xml", "iiwa14_mjx.xml", "scene.xml", "scene_ghost.xml"]
        names += [f"meshes/link_{n}.stl" for n in range(8)]
        diff = [n for n in names if not filecmp.cmp(Path(tmp) / n, OUT / n, shallow=False)]
    if diff:
        print("differs from the generator:", ", ".join(diff))
        return 1
    print("assets/iiwa_mjcf matches tools/convert_iiwa_urdf.py")
    return 0


if __name__ == "__main__":
    sys.exit(main())
