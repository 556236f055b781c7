"""The iiwa assets: models compile, joints/limits/sites as described, FK matches the URDF
(the Panda's FK and converter too; the rest of the second arm: ``test_second_robot.py``)."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from moim.errors import InputError, UnknownNameError
from moim.robots import available_robots, get_robot
from moim.robots.kinematics import Kinematics
from moim.robots.registry import MJCF_ROLES, _load_spec

STUDY_LIMITS = [2.96, 2.09, 2.96, 2.09, 2.96, 2.09, 3.05]


@pytest.fixture(scope="module")
def spec():
    return get_robot("iiwa14")


@pytest.mark.parametrize("role", MJCF_ROLES)
def test_every_model_compiles_and_steps(spec, role):
    m = spec.load_model(role)
    d = mujoco.MjData(m)
    for _ in range(10):
        mujoco.mj_step(m, d)
    assert np.isfinite(d.qpos).all()
    assert [m.joint(j).name for j in spec.joints] == list(spec.joints)


@pytest.mark.parametrize("role", ["robot", "mjx"])
def test_seven_joints_with_the_study_limits(spec, role):
    m = spec.load_model(role)
    assert m.njnt == 7 and m.nu == 7
    np.testing.assert_allclose(m.jnt_range[:, 1], STUDY_LIMITS, atol=0.01)
    np.testing.assert_allclose(m.jnt_range[:, 0], -np.array(STUDY_LIMITS), atol=0.01)
    np.testing.assert_allclose(m.jnt_range, spec.joint_limits)
    np.testing.assert_allclose(m.actuator_forcerange[:, 1], [320, 320, 176, 176, 110, 40, 40])
    assert (m.actuator_ctrlrange == m.jnt_range).all()


def test_mjx_model_has_no_contacts_and_no_meshes(spec):
    m = spec.load_model("mjx")
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert m.nmesh == 0
    assert (m.geom_contype == 0).all() and (m.geom_conaffinity == 0).all()


def test_mjx_model_has_the_same_dynamics_as_the_mesh_model(spec):
    a, b = spec.load_model("robot"), spec.load_model("mjx")
    np.testing.assert_allclose(a.body_mass, b.body_mass)
    np.testing.assert_allclose(a.body_inertia, b.body_inertia)
    np.testing.assert_allclose(a.dof_armature, b.dof_armature)


def test_sites_exist_in_every_model(spec):
    for role in ("robot", "mjx", "scene", "scene_ghost"):
        m = spec.load_model(role)
        for site in spec.site_names:
            assert m.site(site).id >= 0
    ghost = spec.load_model("scene_ghost")
    for j in spec.joints:
        assert ghost.joint(spec.ghost_prefix + j).id >= 0
    assert ghost.nu == 7  # the ghost is not actuated


def test_zero_pose_fk_matches_the_urdf_link_offsets(spec):
    """Shoulder 0.36, elbow +0.42, wrist +0.40, flange +0.126 m straight up (URDF origins)."""
    sites = Kinematics(spec).sites(np.zeros(7))[0]
    np.testing.assert_allclose(sites[:, :2], 0.0, atol=1e-9)
    np.testing.assert_allclose(sites[:, 2], [0.36, 0.78, 1.18, 1.306], atol=1e-9)
    lengths = spec.link_lengths
    assert np.isclose(np.linalg.norm(sites[1] - sites[0]), lengths["upper_arm"])
    assert np.isclose(np.linalg.norm(sites[2] - sites[1]), lengths["forearm"])
    assert np.isclose(np.linalg.norm(sites[3] - sites[2]), lengths["wrist_to_flange"])


def _urdf_fk(q: np.ndarray, urdf: str) -> np.ndarray:
    """Chain the URDF's revolute joint origins by hand: positions (7, 3) of the joint frames."""
    import pybullet_data

    root = ET.parse(f"{pybullet_data.getDataPath()}/{urdf}").getroot()
    joints = [j for j in root.findall("joint") if j.get("type") == "revolute"]
    T = np.eye(4)
    out = []
    for qi, j in zip(q, joints, strict=True):
        o = j.find("origin")
        step = np.eye(4)
        step[:3, :3] = Rotation.from_euler(
            "xyz", [float(x) for x in o.get("rpy").split()]
        ).as_matrix()
        step[:3, 3] = [float(x) for x in o.get("xyz").split()]
        rot = np.eye(4)
        axis = np.array([float(x) for x in j.find("axis").get("xyz").split()])
        rot[:3, :3] = Rotation.from_rotvec(axis * qi).as_matrix()
        T = T @ step @ rot
        out.append(T[:3, 3].copy())
    return np.array(out)


@pytest.mark.parametrize(
    "robot, urdf", [("iiwa14", "kuka_iiwa/model.urdf"), ("panda", "franka_panda/panda.urdf")]
)
def test_fk_matches_the_urdf_at_random_poses(robot, urdf):
    pytest.importorskip("pybullet_data")
    arm = get_robot(robot)
    rng = np.random.default_rng(0)
    kin = Kinematics(arm)
    for _ in range(5):
        q = rng.uniform(arm.joint_limits[:, 0], arm.joint_limits[:, 1])
        np.testing.assert_allclose(kin.links(q)[0], _urdf_fk(q, urdf), atol=1e-9)


@pytest.mark.parametrize("tool", ["convert_iiwa_urdf.py", "convert_panda_urdf.py"])
def test_committed_assets_match_the_converter(tool):
    pytest.importorskip("pybullet_data")
    import subprocess
    import sys

    from moim.paths import REPO_ROOT

    out = subprocess.run(
        [sys.executable, f"tools/{tool}", "--check"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_servos_hold_the_arm_against_gravity(spec):
    m = spec.load_model("robot")
    d = mujoco.MjData(m)
    q = np.array([0.3, 1.0, -0.4, -1.2, 0.5, 0.7, 0.0])
    d.qpos[:] = q
    d.ctrl[:] = q
    for _ in range(480):  # 2 s
        mujoco.mj_step(m, d)
    assert np.abs(d.qpos - q).max() < 0.03  # gravity sag of a PD servo without compensation
    assert np.abs(d.qvel).max() < 1e-3


def test_unknown_robot_lists_the_known_ones():
    with pytest.raises(UnknownNameError, match="iiwa14.*panda"):
        get_robot("ur5e")
    assert "iiwa14" in available_robots()


def test_bad_robot_description_names_the_file(tmp_path, spec):
    raw = json.loads((spec.folder / "robot.json").read_text())
    raw["torque_limits_nm"] = raw["torque_limits_nm"][:3]
    (tmp_path / "robot.json").write_text(json.dumps(raw))
    with pytest.raises(InputError, match="robot.json.*torque_limits_nm"):
        _load_spec(tmp_path / "robot.json")
