"""Loaders on the real bundled files, and their errors on bad ones."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from moim.errors import InputError, UnknownNameError
from moim.motion.human import HumanMotion
from moim.paths import SAMPLES_DIR
from moim.sources import detect_format, load_motion
from moim.sources.bvh import forward_kinematics, load_bvh, parse_bvh
from moim.sources.c3d import load_c3d, read_c3d
from moim.sources.deepmimic import (
    HUMANOID_URDF,
    humanoid_fk,
    load_deepmimic,
    parse_urdf_joints,
    read_clip,
    split_frames,
)
from moim.sources.h36m import load_h36m

DEEPMIMIC = {
    n: SAMPLES_DIR / "deepmimic" / f"humanoid3d_{n}.txt"
    for n in ("dance_a", "dance_b", "walk", "jump")
}
BVH = SAMPLES_DIR / "mocap" / "xia_neutral_16_000.bvh"
C3D = SAMPLES_DIR / "mocap" / "pyomeca_markers_analogs.c3d"
H36M = SAMPLES_DIR / "seed" / "sample_video_h36m17_3d.npz"


def seg(m: HumanMotion) -> np.ndarray:
    """(T, 3) lengths [m] of thorax-shoulder, upper arm, forearm."""
    return np.linalg.norm(np.diff(m.points, axis=1), axis=-1)


def elbow_deg(m: HumanMotion) -> np.ndarray:
    """(T,) elbow flexion [deg]: 0 = straight arm."""
    u, f = m.points[:, 1] - m.points[:, 2], m.points[:, 3] - m.points[:, 2]
    cos = (u * f).sum(-1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(f, axis=-1)
    return 180.0 - np.degrees(np.arccos(np.clip(cos, -1, 1)))


def assert_input_error(exc: pytest.ExceptionInfo, path: Path, *words: str) -> None:
    msg = str(exc.value)
    assert str(path) in msg, msg
    for w in words:
        assert w.lower() in msg.lower(), msg


# ---------------------------------------------------------------- DeepMimic


@pytest.mark.parametrize("clip", sorted(DEEPMIMIC))
@pytest.mark.parametrize("arm", ["right", "left"])
def test_deepmimic_real_clips(clip: str, arm: str) -> None:
    path = DEEPMIMIC[clip]
    m = load_deepmimic(path, arm)
    n_rows = len(json.loads(path.read_text())["Frames"])
    assert m.num_frames == n_rows
    assert m.fps == (30.0 if clip == "walk" else 60.0)
    assert np.isfinite(m.points).all() and np.isfinite(m.other_shoulder).all()
    assert (m.confidence == 1).all()
    s = seg(m)
    # URDF offsets x 0.25: upper arm 1.099152, forearm 1.035788; rigid FK -> no spread.
    np.testing.assert_allclose(s[:, 1], 1.099152 * 0.25, atol=1e-9)
    np.testing.assert_allclose(s[:, 2], 1.035788 * 0.25, atol=1e-9)
    assert s.std(axis=0).max() < 1e-9
    assert m.source == str(path) and m.source_format == "deepmimic"


def test_deepmimic_z_up_and_sides() -> None:
    right, left = (load_deepmimic(DEEPMIMIC["walk"], a) for a in ("right", "left"))
    # Walking: thorax above the wrist, shoulders ~1.3 m up, thorax above the pelvis (root).
    assert (right.points[:, 0, 2] > right.points[:, 3, 2]).mean() > 0.95
    assert 1.1 < right.points[:, 1, 2].mean() < 1.5
    frames, _ = read_clip(DEEPMIMIC["walk"])
    root_y = frames[:, 2]  # y-up root height [m]
    assert (right.points[:, 0, 2] > root_y + 0.3).all()
    # Same thorax, mirrored shoulders: each arm's other shoulder is the other arm's shoulder.
    np.testing.assert_allclose(right.points[:, 0], left.points[:, 0])
    np.testing.assert_allclose(right.other_shoulder, left.points[:, 1])
    width = np.linalg.norm(right.points[:, 1] - left.points[:, 1], axis=-1)
    np.testing.assert_allclose(width, 2 * 0.73244 * 0.25, atol=1e-9)
    # Walk starts facing +x: the right shoulder is on the -y side.
    assert right.points[0, 1, 1] < left.points[0, 1, 1]


def test_deepmimic_fk_matches_pybullet() -> None:
    """Our FK of humanoid.urdf equals pybullet's (globalScaling 0.25) on every frame."""
    p = pytest.importorskip("pybullet")
    joints = parse_urdf_joints(HUMANOID_URDF)
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(HUMANOID_URDF), globalScaling=0.25, physicsClientId=cid)
        index = {
            p.getJointInfo(body, i, physicsClientId=cid)[1].decode(): i
            for i in range(p.getNumJoints(body, physicsClientId=cid))
        }
        worst = 0.0
        for path in DEEPMIMIC.values():
            fields = split_frames(read_clip(path)[0])
            ours = humanoid_fk(path, fields, joints)

            def xyzw(q: np.ndarray) -> list[float]:
                q = q / np.linalg.norm(q)
                return [q[1], q[2], q[3], q[0]]

            for t in range(0, fields["root"].shape[0], 3):
                p.resetBasePositionAndOrientation(
                    body,
                    fields["root_pos"][t].tolist(),
                    xyzw(fields["root"][t]),
                    physicsClientId=cid,
                )
                for name, i in index.items():
                    if name in fields and fields[name].shape[1] == 4:
                        p.resetJointStateMultiDof(
                            body, i, xyzw(fields[name][t]), physicsClientId=cid
                        )
                    elif name in fields:
                        p.resetJointState(body, i, float(fields[name][t, 0]), physicsClientId=cid)
                for name, i in index.items():
                    state = p.getLinkState(
                        body, i, computeForwardKinematics=True, physicsClientId=cid
                    )
                    worst = max(worst, float(np.abs(np.array(state[4]) - ours[name][t]).max()))
    finally:
        p.disconnect(cid)
    assert worst < 1e-5  # pybullet works in float32


def test_deepmimic_bad_files(tmp_path: Path) -> None:
    good = json.loads(DEEPMIMIC["walk"].read_text())
    cases = {
        "empty.txt": ("", "empty"),
        "garbage.txt": ("\x00\x01 not json {", "JSON"),
        "list.txt": ("[1, 2, 3]", "Frames"),
        "noframes.txt": (json.dumps({"Loop": "wrap"}), "Frames"),
        "short_rows.txt": (json.dumps({"Frames": [r[:40] for r in good["Frames"]]}), "44"),
        "one_frame.txt": (json.dumps({"Frames": good["Frames"][:1]}), "at least 2"),
        "strings.txt": (json.dumps({"Frames": [["a"] * 44] * 3}), "not numbers"),
        "truncated.txt": (DEEPMIMIC["walk"].read_text()[:500], "JSON"),
    }
    nan_rows = [list(r) for r in good["Frames"]]
    nan_rows[5][3] = float("nan")
    cases["nan.txt"] = (json.dumps({"Frames": nan_rows}), "NaN")
    zero_q = [list(r) for r in good["Frames"]]
    zero_q[2][4:8] = [0, 0, 0, 0]
    cases["zero_quat.txt"] = (json.dumps({"Frames": zero_q}), "zero length")
    for name, (text, word) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(InputError) as exc:
            load_deepmimic(path, "right")
        assert_input_error(exc, path, word)


# ---------------------------------------------------------------- BVH


@pytest.mark.parametrize("arm", ["right", "left"])
def test_bvh_real_file(arm: str) -> None:
    m = load_bvh(BVH, arm)
    assert m.num_frames == 150 and m.fps == 120.0
    assert np.isfinite(m.points).all() and np.isfinite(m.other_shoulder).all()
    assert m.notes["scale_m_per_unit"] == pytest.approx(0.056444)
    s = seg(m)
    assert s.std(axis=0).max() < 1e-9
    offsets = {"right": (5.2419, 3.44417), "left": (4.983, 3.48356)}[arm]
    np.testing.assert_allclose(s[0, 1:], np.array(offsets) * 0.056444, rtol=1e-6)
    assert 0.2 < s[0, 1] < 0.4 and 0.15 < s[0, 2] < 0.4
    assert m.notes["joints"]["shoulder"] == ("RightArm" if arm == "right" else "LeftArm")
    # PROVENANCE: a jump with both arms swinging, elbow 1-125 deg.
    e = elbow_deg(m)
    assert e.min() < 5 and 110 < e.max() < 130


def test_bvh_z_up_and_sides() -> None:
    skel, values, _ = parse_bvh(BVH)
    world = forward_kinematics(skel, values)  # file units, y up
    head, hips = skel.names.index("Head"), skel.names.index("Hips")
    assert (world[:, head, 1] > world[:, hips, 1] + 5).all()
    right, left = load_bvh(BVH, "right"), load_bvh(BVH, "left")
    zhead = world[:, head, 1] * 0.056444
    np.testing.assert_allclose(
        right.points[:, 0, 2], world[:, skel.names.index("Neck"), 1] * 0.056444
    )
    assert (zhead > right.points[:, 0, 2]).all()  # z up: the head above the thorax
    np.testing.assert_allclose(right.other_shoulder, left.points[:, 1])
    np.testing.assert_allclose(right.points[:, 0], left.points[:, 0])
    # Shoulders on opposite sides of the thorax, ~0.3-0.45 m apart.
    width = np.linalg.norm(right.points[:, 1] - left.points[:, 1], axis=-1)
    assert 0.3 < width.mean() < 0.45


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def test_bvh_fk_matches_matrix_product() -> None:
    """FK = explicit 3x3 products in channel order (Rz @ Ry @ Rx for CMU), root to hand."""
    skel, values, _ = parse_bvh(BVH)
    world = forward_kinematics(skel, values)
    chain, j = [], skel.names.index("RightHand")
    while j >= 0:
        chain.insert(0, j)
        j = skel.parents[j]
    for t in (0, 77, 149):
        pos, rot = np.zeros(3), np.eye(3)
        for j in chain:
            trans = skel.offsets[j].copy()
            local = np.eye(3)
            for k, ch in enumerate(skel.channels[j]):
                v = values[t, skel.first_channel[j] + k]
                if ch.endswith("position"):
                    trans["XYZ".index(ch[0])] = v
                else:
                    local = local @ _rot(ch[0], v)
            pos, rot = pos + rot @ trans, rot @ local
            np.testing.assert_allclose(world[t, j], pos, atol=1e-9)


def _bvh_in_metres(text: str, scale: float) -> str:
    """The same BVH with every length multiplied by ``scale`` (offsets, root position)."""
    out, in_motion = [], False
    for line in text.splitlines():
        words = line.split()
        if words[:1] == ["OFFSET"]:
            line = "OFFSET " + " ".join(f"{float(v) * scale:.9f}" for v in words[1:])
        elif in_motion and words:
            vals = [float(v) for v in words]
            vals[:3] = [v * scale for v in vals[:3]]
            line = " ".join(f"{v:.9f}" for v in vals)
        if line.startswith("Frame Time"):
            in_motion = True
        out.append(line)
    return "\n".join(out) + "\n"


def test_bvh_units_are_guessed_and_overridable(tmp_path: Path) -> None:
    cmu = load_bvh(BVH, "right")
    metres = tmp_path / "metres.bvh"
    metres.write_text(_bvh_in_metres(BVH.read_text(), 0.056444))
    m = load_bvh(metres, "right")
    assert m.notes["scale_m_per_unit"] == 1.0
    np.testing.assert_allclose(m.points, cmu.points, atol=1e-6)
    given = load_bvh(metres, "right", scale=1.0, up="y")
    np.testing.assert_allclose(given.points, m.points)
    with pytest.raises(InputError) as exc:
        load_bvh(BVH, "right", scale=0.01)  # as if centimetres: an 5 cm upper arm
    assert_input_error(exc, BVH, "unit", "scale")


MINI_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT Neck
    {
      OFFSET 0 10 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 5 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.01
0 90 0 0 0 0 0 0 0 0 0 0
0 90 0 0 0 0 0 0 0 0 0 0
"""


def test_bvh_bad_files(tmp_path: Path) -> None:
    text = BVH.read_text()
    cases = {
        "empty.bvh": ("", "empty"),
        "garbage.bvh": ("just some words\nnothing else\n", "HIERARCHY"),
        "noarms.bvh": (MINI_BVH, "no joint for the right arm"),
        "truncated.bvh": (text[: int(len(text) * 0.6)], "truncated"),
        "no_motion.bvh": (text.split("MOTION")[0], "MOTION section"),
        "fewframes.bvh": (text.replace("Frames: 150", "Frames: 160"), "truncated"),
        "nan.bvh": (text.replace("19.920051", "nan", 1), "NaN"),
        "words.bvh": (text.replace("19.920051", "abc", 1), "not numbers"),
    }
    for name, (body, word) in cases.items():
        path = tmp_path / name
        path.write_text(body)
        with pytest.raises(InputError) as exc:
            load_bvh(path, "right")
        assert_input_error(exc, path, word)
    binary = tmp_path / "binary.bvh"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InputError) as exc:
        load_bvh(binary, "left")
    assert_input_error(exc, binary)


# ---------------------------------------------------------------- C3D


def test_c3d_real_file() -> None:
    m = load_c3d(C3D, "right")
    assert m.num_frames == 580 and m.fps == 100.0
    s = seg(m)
    # PROVENANCE: acromion->elbow 0.309 m, elbow->wrist 0.261 m, elbow 25-138 deg.
    assert np.nanmean(s[:, 1]) == pytest.approx(0.309, abs=0.005)
    assert np.nanmean(s[:, 2]) == pytest.approx(0.261, abs=0.005)
    assert np.nanstd(s[:, 1]) < 0.02 and np.nanstd(s[:, 2]) < 0.02
    e = elbow_deg(m)
    assert np.nanmin(e) == pytest.approx(25, abs=1.5) and np.nanmax(e) == pytest.approx(
        138, abs=1.5
    )
    # Gaps: the STYLu marker drops out in 29 frames -> wrist NaN, confidence 0 there only.
    missing = ~np.isfinite(m.points).all(-1)
    np.testing.assert_array_equal(missing, m.confidence == 0)
    assert missing[:, :3].sum() == 0 and missing[:, 3].sum() == 29
    gaps = m.notes["gaps"]
    assert gaps["wrist"]["frames"] == 29 and gaps["wrist"]["longest_run"] == 14
    assert set(gaps["markers"]) == {"STYLu"}
    assert m.notes["markers"]["elbow"] == ["EPICl", "EPICm"]
    # z up: the thorax above the pelvis (ASIS) and the acromion above the elbow on average.
    labels, xyz, _, _ = read_c3d(C3D)
    short = [lab.split(":")[-1] for lab in labels]
    asis = xyz[:, [short.index("ASISr"), short.index("ASISl")]].mean(axis=1)
    assert (m.points[:, 0, 2] > asis[:, 2] + 0.2).all()
    # The mirrored other shoulder: as far from the thorax as the shoulder, on the other side.
    d_sh = np.linalg.norm(m.points[:, 1] - m.points[:, 0], axis=-1)
    d_other = np.linalg.norm(m.other_shoulder - m.points[:, 0], axis=-1)
    np.testing.assert_allclose(d_sh, d_other, rtol=1e-9)
    width = np.linalg.norm(m.points[:, 1] - m.other_shoulder, axis=-1)
    assert 0.2 < width.mean() < 0.45


def test_c3d_left_arm_is_a_clear_error() -> None:
    with pytest.raises(InputError) as exc:
        load_c3d(C3D, "left")
    assert_input_error(exc, C3D, "left-arm", "ACRO_tip", "EPICl", "right side")


def test_c3d_bad_files(tmp_path: Path) -> None:
    raw = C3D.read_bytes()
    cases = {
        "empty.c3d": (b"", "empty"),
        "garbage.c3d": (b"hello world" * 100, "not a readable C3D"),
        "header_only.c3d": (raw[:600], "not a readable C3D"),
        "truncated.c3d": (raw[: len(raw) // 2], "truncated"),
    }
    for name, (body, word) in cases.items():
        path = tmp_path / name
        path.write_bytes(body)
        with pytest.raises(InputError) as exc:
            load_c3d(path, "right")
        assert_input_error(exc, path, word)


# ---------------------------------------------------------------- H3.6M + dispatch


def test_h36m_sample() -> None:
    rec = np.load(H36M)["reconstruction"]
    right, left = load_h36m(H36M, "right"), load_h36m(H36M, "left")
    np.testing.assert_array_equal(right.points, rec[:, [8, 14, 15, 16]])
    np.testing.assert_array_equal(left.points, rec[:, [8, 11, 12, 13]])
    np.testing.assert_array_equal(right.other_shoulder, rec[:, 11])
    assert right.num_frames == 255 and right.fps == 30.0
    s = seg(right)
    assert 0.2 < s[:, 1].mean() < 0.35 and 0.15 < s[:, 2].mean() < 0.3


def test_h36m_bad_files(tmp_path: Path) -> None:
    rec = np.load(H36M)["reconstruction"]
    wrong_key, wrong_shape, all_nan = (tmp_path / n for n in ("k.npz", "s.npz", "n.npz"))
    np.savez(wrong_key, poses=rec)
    np.savez(wrong_shape, reconstruction=rec[:, :16])
    nan = rec.copy()
    nan[:, 14] = np.nan
    np.savez(all_nan, reconstruction=nan)
    for path, word in ((wrong_key, "reconstruction"), (wrong_shape, "shape"), (all_nan, "NaN")):
        with pytest.raises(InputError) as exc:
            load_h36m(path, "right")
        assert_input_error(exc, path, word)
    some_nan = tmp_path / "some.npz"
    nan = rec.copy()
    nan[3:5, 15] = np.nan
    np.savez(some_nan, reconstruction=nan)
    m = load_h36m(some_nan, "right")
    assert m.notes["nan_frame_count"] == 2 and (m.confidence[3:5, 2] == 0).all()


@pytest.mark.parametrize(
    ("path", "fmt"),
    [(H36M, "h36m"), (DEEPMIMIC["jump"], "deepmimic"), (BVH, "bvh"), (C3D, "c3d")],
)
def test_detect_and_load_motion(path: Path, fmt: str) -> None:
    assert detect_format(path) == fmt
    m = load_motion(path)
    assert m.source_format == fmt and m.arm == "right" and m.source == str(path)


def test_load_motion_errors(tmp_path: Path) -> None:
    unknown = tmp_path / "motion.xyz"
    unknown.write_text("1 2 3")
    with pytest.raises(InputError) as exc:
        load_motion(unknown)
    assert_input_error(exc, unknown, "unknown file type")
    missing = tmp_path / "nothing.bvh"
    with pytest.raises(InputError) as exc:
        load_motion(missing)
    assert_input_error(exc, missing, "does not exist")
    with pytest.raises(InputError) as exc:
        load_motion(missing, format="c3d")
    assert_input_error(exc, missing, "does not exist")
    with pytest.raises(UnknownNameError, match="known: left, right"):
        load_motion(BVH, arm="middle")
    with pytest.raises(UnknownNameError, match="bvh"):
        load_motion(BVH, format="fbx")


@pytest.mark.parametrize(
    "path", [H36M, DEEPMIMIC["dance_a"], BVH, C3D], ids=["h36m", "deepmimic", "bvh", "c3d"]
)
def test_human_motion_round_trip(path: Path, tmp_path: Path) -> None:
    m = load_motion(path)
    out = m.save(tmp_path / "motion.npz")
    back = HumanMotion.load(out)
    assert detect_format(out) == "human_motion"
    for key in ("points", "confidence", "other_shoulder"):
        np.testing.assert_array_equal(getattr(back, key), getattr(m, key))
    assert (back.fps, back.arm, back.source, back.source_format) == (
        m.fps,
        m.arm,
        m.source,
        m.source_format,
    )
    assert back.notes == json.loads(json.dumps(m.notes))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["motion.npz"]  # no temp files left
