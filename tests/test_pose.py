"""moim extract: real video -> HumanMotion, the mapping, the filter, person choice, bad input."""

from __future__ import annotations

import argparse
import json
import warnings

import numpy as np
import pytest

pytest.importorskip("mediapipe")
cv2 = pytest.importorskip("cv2")

from moim.config import apply_overrides  # noqa: E402
from moim.errors import ConfigError, InputError  # noqa: E402
from moim.motion.human import HumanMotion  # noqa: E402
from moim.paths import SAMPLES_DIR  # noqa: E402
from moim.pose import cli, filtering, mapping  # noqa: E402
from moim.pose.extract import default_config, extract_video, landmarks_to_motion  # noqa: E402
from moim.pose.person import choose_person  # noqa: E402
from moim.sources import load_motion  # noqa: E402

SLP = SAMPLES_DIR / "videos" / "slp_pose_test_video.mp4"  # 58 frames, upper body


def run_cli(*argv: str) -> int:
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    return cli.run(p.parse_args([*argv, "--no-progress"]))


@pytest.fixture(scope="module")
def slp():
    return extract_video(SLP, arm="right", progress=False)


# ---------------------------------------------------------------- the real clip


def test_real_clip_landmarks_lengths_hand(slp):
    m = slp.motion
    assert m.num_frames == 58 and m.fps == pytest.approx(29.9167, abs=1e-3)
    assert m.notes["detection_rate"] == 1.0
    assert np.isfinite(m.points).all() and (m.confidence > 0).all()
    seg = np.linalg.norm(np.diff(m.points, axis=1), axis=-1)  # (T, 3)
    for i in (1, 2):  # upper arm, forearm
        assert ((seg[:, i] > 0.15) & (seg[:, i] < 0.45)).all(), seg[:, i]
        assert seg[:, i].std() < 0.2 * seg[:, i].mean()
    assert m.hand_closed is not None and m.hand_confidence is not None
    ok = np.isfinite(m.hand_closed)
    assert ok.mean() > 0.9
    assert np.isin(m.hand_closed[ok], (0.0, 1.0)).all()
    assert ((m.hand_confidence >= 0) & (m.hand_confidence <= 1)).all()
    # z up: thorax above pelvis, head above thorax, in every frame.
    h = m.h36m17
    assert (h[:, 8, 2] > h[:, 0, 2] + 0.2).all() and (h[:, 10, 2] > h[:, 8, 2]).all()
    assert m.notes["filter"]["filter"] == "butterworth_zero_phase"
    assert "rule" in m.notes["person"]


def test_cli_writes_motion_and_overlay(tmp_path):
    out, ov = tmp_path / "m.npz", tmp_path / "ov.mp4"
    assert run_cli(str(SLP), "-o", str(out), "--overlay", str(ov), "--arm", "left") == 0
    m = HumanMotion.load(out)
    assert m.arm == "left" and m.source_format == "mediapipe" and m.h36m17.shape == (58, 17, 3)
    # the left arm's shoulder is on +y (the person's left, facing +x)
    assert (m.points[:, 1, 1] > m.other_shoulder[:, 1]).all()
    cap = cv2.VideoCapture(str(ov))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 58
    assert (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))) == (
        540,
        720,
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz", "ov.mp4"]  # no temp files


def test_mediapipe_hands_channel_agrees_with_pose_hands(slp):
    cfg = apply_overrides(default_config(), ["hands.method=mediapipe_hands"])
    m = extract_video(SLP, arm="right", cfg=cfg, progress=False).motion
    assert m.notes["hands"] == "mediapipe_hands"
    found = np.isfinite(m.hand_closed)
    assert found.mean() > 0.2  # the right hand is in view in part of the clip
    assert (m.hand_confidence[~found] == 0).all() and (m.hand_confidence[found] > 0).all()
    agree = (m.hand_closed[found] == slp.motion.hand_closed[found]).mean()
    assert agree > 0.6  # the cheap pose cue mostly agrees with the hand model


# ---------------------------------------------------------------- mapping


def test_rotation_is_proper_and_z_up():
    r = mapping.R_MP_TO_WORLD
    assert np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    # MediaPipe: y down, z away from camera, x image right.
    assert np.allclose(mapping.mp_to_world([0, -1, 0]), [0, 0, 1])  # up
    assert np.allclose(mapping.mp_to_world([0, 0, -1]), [1, 0, 0])  # toward camera
    assert np.allclose(mapping.mp_to_world([1, 0, 0]), [0, 1, 0])  # image right


def test_mapping_to_h36m_and_arm_chain():
    rng = np.random.default_rng(0)
    lm = rng.normal(size=(5, 33, 3))
    vis = rng.uniform(0.1, 1.0, size=(5, 33))
    h, c = mapping.to_h36m17(lm, vis)
    mp = mapping.MP
    assert np.allclose(h[:, 0], (lm[:, mp["l_hip"]] + lm[:, mp["r_hip"]]) / 2)
    assert np.allclose(h[:, 8], (lm[:, mp["l_shoulder"]] + lm[:, mp["r_shoulder"]]) / 2)
    assert np.allclose(h[:, 7], (h[:, 0] + h[:, 8]) / 2)
    pairs = {1: "r_hip", 2: "r_knee", 3: "r_ankle", 4: "l_hip", 5: "l_knee", 6: "l_ankle",
             9: "nose", 11: "l_shoulder", 12: "l_elbow", 13: "l_wrist", 14: "r_shoulder",
             15: "r_elbow", 16: "r_wrist"}  # fmt: skip
    for j, name in pairs.items():
        assert np.allclose(h[:, j], lm[:, mp[name]]) and np.allclose(c[:, j], vis[:, mp[name]])
    assert np.allclose(c[:, 8], np.minimum(vis[:, 11], vis[:, 12]))
    right = mapping.arm_chain(h, "right")
    assert np.allclose(right[:, 1:], lm[:, [12, 14, 16]]) and np.allclose(right[:, 0], h[:, 8])
    assert np.allclose(mapping.arm_chain(h, "left")[:, 1:], lm[:, [11, 13, 15]])
    # the whole pipeline with the filter off = rotation + mapping
    cfg = apply_overrides(default_config(), ["filter.method=off"])
    m = landmarks_to_motion(lm, vis, fps=30.0, arm="right", source="synthetic", cfg=cfg)
    assert np.allclose(m.points, mapping.mp_to_world(right))
    assert np.allclose(m.other_shoulder, mapping.mp_to_world(lm[:, 11]))


# ---------------------------------------------------------------- filtering


def test_filter_keeps_sine_amplitude_and_removes_noise():
    fps, t = 30.0, np.arange(150) / 30.0
    clean = np.stack([0.2 * np.sin(2 * np.pi * 1.0 * t), 0.1 * np.cos(2 * np.pi * 0.5 * t),
                      np.zeros_like(t)], axis=1)  # fmt: skip
    noisy = clean + np.random.default_rng(1).normal(scale=0.01, size=clean.shape)
    valid = np.ones(len(t), bool)
    out, info = filtering.smooth(noisy, valid, fps=fps, cutoff_hz=4.0, order=2)
    assert info["filter"] == "butterworth_zero_phase"
    kept = filtering.amplitude(out) / filtering.amplitude(clean)
    assert 0.97 < kept < 1.03
    assert filtering.jitter(out) < filtering.jitter(noisy) / 5
    assert np.sqrt(np.mean((out - clean) ** 2)) < 0.5 * np.sqrt(np.mean((noisy - clean) ** 2))
    # no phase lag: the filtered peak stays within one frame of the clean one
    assert abs(int(np.argmax(out[30:60, 0])) - int(np.argmax(clean[30:60, 0]))) <= 1


def test_gaps_short_filled_long_reported():
    t = np.arange(100) / 30.0
    x = np.stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), t], axis=1)
    valid = np.ones(100, bool)
    valid[[0, 1]] = False  # at the start: never extrapolated
    valid[20:23] = False  # short
    valid[50:70] = False  # long
    holed = np.where(valid[:, None], x, np.nan)
    filled, rep = filtering.fill_short_gaps(holed, valid, max_gap=5)
    assert rep.filled == [(20, 23)] and rep.long == [(0, 2), (50, 70)]
    assert np.allclose(filled[20:23], x[20:23], atol=2e-3)
    assert np.isnan(filled[50:70]).all() and np.isnan(filled[:2]).all()


def test_gap_interpolation_in_motion_confidence():
    rng = np.random.default_rng(2)
    base = rng.normal(scale=0.3, size=(1, 33, 3))
    lm = np.repeat(base, 40, axis=0) + 0.001 * np.arange(40)[:, None, None]
    lm[10:12] = np.nan  # short: interpolated, half confidence
    lm[25:35] = np.nan  # long at 30 fps with max_gap_s=0.25 (7 frames): stays missing
    m = landmarks_to_motion(lm, None, fps=30.0, arm="right", source="synthetic")
    assert np.isfinite(m.points[10:12]).all() and (m.confidence[10:12] == 0.5).all()
    assert np.isnan(m.points[25:35]).all() and (m.confidence[25:35] == 0).all()
    assert m.notes["gaps"]["long_gaps"] == [[25, 35]]
    assert m.notes["detection_rate"] == pytest.approx(28 / 40)


# ---------------------------------------------------------------- person choice


def _person(cx, cy, scale, n):
    """Normalised image landmarks of a stick person centred at (cx, cy) for n frames."""
    lm = np.zeros((n, 33, 2))
    lm[:] = [cx, cy]
    lm[:, [11, 12], 1] = cy - scale / 2  # shoulders above
    lm[:, [23, 24], 1] = cy + scale / 2  # hips below
    lm[:, [11, 23], 0] += scale / 4
    lm[:, [12, 24], 0] -= scale / 4
    return lm


def test_person_switch_keeps_the_central_large_one():
    central = _person(0.5, 0.5, 0.4, 50)
    side = _person(0.1, 0.3, 0.1, 50)
    img = central.copy()
    img[20:30] = side[20:30]  # the tracker jumped to a small person at the side, then back
    keep, rep = choose_person(img, np.ones(50, bool), 640, 480)
    assert rep["tracks"] == 2
    assert keep[:20].all() and not keep[20:30].any() and keep[30:].all()
    # the side person seen for longer still loses to the central, larger one
    img2 = side.copy()
    img2[:15] = central[:15]
    keep2, _ = choose_person(img2, np.ones(50, bool), 640, 480)
    assert keep2[:15].all() and not keep2[15:].any()


# ---------------------------------------------------------------- bad input


def _write_video(path, frames, fps=10.0, fourcc="mp4v"):
    h, w = frames[0].shape[:2]
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    assert wr.isOpened()
    for f in frames:
        wr.write(f)
    wr.release()
    return path


def _expect_input_error(video, tmp_path, match, *extra):
    out = tmp_path / "out.npz"
    with pytest.raises(InputError, match=match) as e:
        run_cli(str(video), "-o", str(out), *extra)
    assert e.value.path is not None and e.value.path.name == video.name
    assert not out.exists() and not list(tmp_path.glob(".out.npz*"))


def test_no_person(tmp_path):
    frames = [np.full((240, 320, 3), 90 + 10 * i, np.uint8) for i in range(8)]
    _expect_input_error(_write_video(tmp_path / "empty_room.mp4", frames), tmp_path,
                        "no person detected in any frame")  # fmt: skip


def test_corrupt_empty_missing_files(tmp_path):
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(np.random.default_rng(0).bytes(20000))
    _expect_input_error(garbage, tmp_path, "cannot be opened as a video")
    truncated = tmp_path / "truncated.mp4"
    truncated.write_bytes(SLP.read_bytes()[:5000])
    _expect_input_error(truncated, tmp_path, "cannot be opened|no frame could be decoded")
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    _expect_input_error(empty, tmp_path, "file is empty")
    _expect_input_error(tmp_path / "nope.mp4", tmp_path, "does not exist")


def test_unsupported_codec(tmp_path):
    frames = [np.full((48, 64, 3), 40 * i, np.uint8) for i in range(4)]
    avi = _write_video(tmp_path / "ok.avi", frames, fourcc="MJPG")
    bad = tmp_path / "unknown_codec.avi"
    data = avi.read_bytes()
    assert data.count(b"MJPG") >= 1
    bad.write_bytes(data.replace(b"MJPG", b"ZZZ9"))  # a fourcc no decoder knows
    _expect_input_error(bad, tmp_path, "codec")


def test_still_images(tmp_path):
    img = np.full((64, 64, 3), 128, np.uint8)
    png = tmp_path / "photo.png"
    cv2.imwrite(str(png), img)
    _expect_input_error(png, tmp_path, "still image")
    disguised = tmp_path / "photo_renamed.mp4"  # a PNG with a video name: one frame
    disguised.write_bytes(png.read_bytes())
    _expect_input_error(disguised, tmp_path, "need at least 2|cannot be opened")
    one = _write_video(tmp_path / "one_frame.mp4", [img])
    _expect_input_error(one, tmp_path, "need at least 2")


def test_huge_resolution_downscaled_or_refused(tmp_path):
    cap = cv2.VideoCapture(str(SLP))
    frames = []
    for _ in range(6):
        ok, f = cap.read()
        frames.append(cv2.resize(f, (2160, 2880)))  # 4x: 6.2 MP
    cap.release()
    big = _write_video(tmp_path / "big.avi", frames, fps=30.0, fourcc="MJPG")
    with pytest.warns(UserWarning, match="downscaling"):
        ex = extract_video(big, progress=False)
    assert ex.info.size == (960, 1280) and ex.motion.notes["detection_rate"] > 0.8
    _expect_input_error(big, tmp_path, "above the limit", "--set", "video.max_pixels=4000000")


def test_bad_settings(tmp_path):
    out = tmp_path / "o.npz"
    with pytest.raises(ConfigError, match="does not bundle"):
        run_cli(str(SLP), "-o", str(out), "--model-complexity", "2")
    with pytest.raises(ConfigError, match="unknown config key"):
        run_cli(str(SLP), "-o", str(out), "--set", "filter.cutof_hz=3")
    with pytest.raises(InputError, match=r"\.npz"):
        run_cli(str(SLP), "-o", str(tmp_path / "o.json"))
    assert not out.exists()


def test_bad_output_paths_fail_before_extraction(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    (tmp_path / "folder.npz").mkdir()
    out = tmp_path / "o.npz"
    cases = [
        (["-o", str(blocker / "o.npz")], "is a file, not a folder"),
        (["-o", str(out), "--overlay", str(blocker / "ov.mp4")], "is a file, not a folder"),
        (["-o", str(tmp_path)], "is a folder"),
        (["-o", str(tmp_path / "o.txt")], "must be an .npz"),
        (["-o", f"{out}/"], "ends in a slash"),  # wrote o.npz before
        (["-o", str(out), "--overlay", f"{tmp_path}/ov.mp4/"], "ends in a slash"),
        (["-o", str(tmp_path / "folder.npz")], "is a folder"),
        (["-o", str(out), "--overlay", str(SLP)], "overwrite the input video"),
    ]
    for argv, words in cases:
        with pytest.raises(InputError, match=words):
            run_cli(str(SLP), *argv)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker", "folder.npz"]  # nothing new


# ---------------------------------------------------------------- mediapipe loader


def test_mediapipe_landmarks_loader_round_trip(slp, tmp_path):
    f = tmp_path / "landmarks.npz"
    np.savez(f, world_landmarks=slp.raw_world, visibility=slp.visibility, fps=slp.motion.fps)
    m = load_motion(f)  # format detected from the key
    assert m.source_format == "mediapipe" and m.fps == slp.motion.fps
    assert np.allclose(m.points, slp.motion.points) and np.allclose(m.h36m17, slp.motion.h36m17)
    assert np.allclose(m.confidence, slp.motion.confidence)
    back = HumanMotion.load(m.save(tmp_path / "motion.npz"))
    assert np.allclose(back.points, m.points) and json.dumps(back.notes)


def test_mediapipe_landmarks_loader_bad_inputs(tmp_path):
    good = np.random.default_rng(3).normal(size=(10, 33, 3))
    cases = {
        "shape": ({"world_landmarks": good[:, :17]}, "expected \\(T, 33, 3\\)"),
        "one_frame": ({"world_landmarks": good[:1]}, "need at least 2"),
        "all_nan": ({"world_landmarks": np.full((5, 33, 3), np.nan)}, "no person detected"),
        "inf": ({"world_landmarks": np.where(good > 2, np.inf, good)}, "infinite"),
        "vis_shape": ({"world_landmarks": good, "visibility": np.ones((10, 17))}, "visibility"),
        "vis_range": (
            {"world_landmarks": good, "visibility": np.full((10, 33), 2.0)},
            "\\[0, 1\\]",
        ),
        "fps": ({"world_landmarks": good, "fps": -1.0}, "fps"),
        "no_key": ({"landmarks": good}, "world_landmarks"),
        "text": ({"world_landmarks": np.array(["a"] * 3)}, "numeric"),
    }
    for name, (arrays, match) in cases.items():
        f = tmp_path / f"{name}.npz"
        np.savez(f, **arrays)
        with pytest.raises(InputError, match=match) as e:
            load_motion(f, format="mediapipe")
        assert e.value.path == f, name
    ok = tmp_path / "ok.npz"
    np.savez(ok, world_landmarks=good)  # no fps: defaults to 30
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_motion(ok, arm="left").fps == 30.0
