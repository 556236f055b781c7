"""Retargeting: the study's maths reproduced, FK round trip, limits, determinism, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from moim.cli import main as moim_main
from moim.errors import ConfigError, InputError
from moim.motion.human import HumanMotion
from moim.motion.reference import ReferenceMotion
from moim.paths import SAMPLES_DIR
from moim.retarget import default_config, retarget
from moim.retarget.base_matching import base_match
from moim.retarget.densify import fill_gaps, interpolate_jumps
from moim.retarget.quality import elbow_flips, format_report, quality_report
from moim.retarget.rescale import rescale_chain
from moim.robots import get_robot
from moim.robots.kinematics import Kinematics
from moim.sources import load_motion

SEED = SAMPLES_DIR / "seed"
H36M = SEED / "sample_video_h36m17_3d.npz"
FAST = {"quality.compare_unsmoothed": False}


@pytest.fixture(scope="module")
def spec():
    return get_robot("iiwa14")


@pytest.fixture(scope="module")
def sample():
    return load_motion(H36M)


def short(motion: HumanMotion, n: int) -> HumanMotion:
    return HumanMotion(
        points=motion.points[:n],
        fps=motion.fps,
        arm=motion.arm,
        source=motion.source,
        source_format=motion.source_format,
        other_shoulder=motion.other_shoulder[:n],
    )


# --- the study's maths -------------------------------------------------------------------


def test_base_matching_reproduces_study_sample(sample):
    study = np.load(SEED / "sample_video_arm4_retargeted.npz")["reconstruction"]
    ours = rescale_chain(base_match(sample.points), (0.34, 0.40, 0.40), sequential=True)
    assert ours.shape == study.shape == (255, 4, 3)
    assert np.abs(ours - study).max() < 1e-6
    # thorax at the origin, straight below the shoulder; segment lengths as set
    assert np.allclose(ours[:, 0], 0) and np.allclose(ours[:, 1, :2], 0, atol=1e-12)
    assert np.allclose(np.linalg.norm(np.diff(ours, axis=1), axis=-1), [0.34, 0.40, 0.40])


def test_direction_keeping_rescale_is_not_the_studys(sample):
    """FACTS.md's wording (each segment keeps its direction) does not give the study's file."""
    study = np.load(SEED / "sample_video_arm4_retargeted.npz")["reconstruction"]
    kept = rescale_chain(base_match(sample.points), (0.34, 0.40, 0.40), sequential=False)
    assert np.abs(kept - study).max() > 0.1
    seg = np.diff(base_match(sample.points), axis=1)
    new = np.diff(kept, axis=1)
    cos = np.sum(seg * new, -1) / np.linalg.norm(seg, axis=-1) / np.linalg.norm(new, axis=-1)
    assert np.allclose(cos, 1.0)


def test_jump_interpolation_inserts_points_like_the_study():
    q = np.zeros((10, 6))
    q[5:, 1] = 1.0  # one jump between rows 4 and 5
    dense, u = interpolate_jumps(q, 0.5, 150)
    assert dense.shape == (160, 6)
    assert np.allclose(u[5:155], np.linspace(4, 5, 150)) and u[155] == 5.0
    assert np.allclose(dense[[0, 4, 155, 159]], q[[0, 4, 5, 9]])


def test_faithful_mode_within_limits_and_one_row_per_control_step(sample, spec):
    ref = retarget(short(sample, 60), "faithful", overrides={"densify.upsample_frames": 300})
    assert ref.mode == "faithful" and ref.dt == pytest.approx(20 / 240)
    assert ref.quality["max_limit_violation_rad"] == 0.0
    assert np.all(ref.qpos[:, 6] == 0.0)  # only 6 joints kept
    lo, hi = spec.joint_limits[:, 0], spec.joint_limits[:, 1]
    assert np.all((ref.qpos >= lo) & (ref.qpos <= hi))
    assert ref.num_frames >= 300 and np.all(np.diff(ref.source_time) >= -1e-12)


# --- improved mode -----------------------------------------------------------------------


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _human_arm(upper: np.ndarray, fore: np.ndarray, fps: float) -> HumanMotion:
    """A human arm (other lengths, yawed, offset) whose upper arm and forearm point along
    the (T, 3) robot-frame directions ``upper`` and ``fore``."""
    yaw = np.deg2rad(30.0)
    fwd, up = np.array([np.cos(yaw), np.sin(yaw), 0.0]), np.array([0.0, 0.0, 1.0])
    right = np.cross(fwd, up)
    m = np.stack([fwd, up, right], axis=1)  # robot x, y, z -> human forward, up, right
    thorax = np.array([0.5, -0.2, 1.3])
    shoulder = np.broadcast_to(thorax + 0.18 * right, (len(upper), 3))
    elbow = shoulder + 0.30 * _unit(upper) @ m.T
    wrist = elbow + 0.25 * _unit(fore) @ m.T
    pts = np.stack([np.broadcast_to(thorax, shoulder.shape), shoulder, elbow, wrist], axis=1)
    return HumanMotion(
        points=pts,
        fps=fps,
        arm="right",
        source="synthetic",
        source_format="test",
        other_shoulder=np.broadcast_to(thorax - 0.18 * right, shoulder.shape).copy(),
    )


def _synthetic_motion(spec, q_star: np.ndarray, fps: float) -> HumanMotion:
    """A human-like arm (other lengths, yawed, offset) whose robot mapping is FK(q*)."""
    sites = Kinematics(spec).sites(q_star)  # (T, 4, 3): shoulder, elbow, wrist, ee
    return _human_arm(sites[:, 1] - sites[:, 0], sites[:, 2] - sites[:, 1], fps)


def _smooth_q(
    spec, n: int, fps: float, seed: int = 0, centre=(0.3, 1.0, 0.0, 1.1), rest=None
) -> np.ndarray:
    """Joints 1-4 swing smoothly about ``centre`` [rad]; joints 5-7 hold ``rest`` (default 0)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fps
    centre = np.asarray(centre, float)
    amp = np.array([0.5, 0.35, 0.5, 0.45])
    q = np.zeros((n, 7)) if rest is None else np.tile(rest, (n, 1)).astype(float)
    for j in range(4):
        f, ph = rng.uniform(0.1, 0.25, 2), rng.uniform(0, 2 * np.pi, 2)
        q[:, j] = centre[j] + amp[j] * 0.5 * (
            np.sin(2 * np.pi * f[0] * t + ph[0]) + np.sin(2 * np.pi * f[1] * t + ph[1])
        )
    assert np.all(np.abs(np.diff(q, axis=0)) * fps < spec.velocity_limits)
    return q


def test_fk_of_q_star_retargets_to_q_star(spec):
    fps = 50.0
    q_star = _smooth_q(spec, 150, fps)
    motion = _synthetic_motion(spec, q_star, fps)
    ref = retarget(
        motion,
        "improved",
        overrides={
            **FAST,
            "smoothing.cutoff_hz": 0.0,
            "timing.pace": "realtime",
            "timing.dt": 1 / fps,
        },
    )
    assert ref.num_frames == len(q_star)
    truth = Kinematics(spec).sites(q_star)
    assert np.abs(ref.human_points[:, 1:] - truth[:, :3]).max() < 1e-9  # mapping is exact
    assert np.linalg.norm(ref.site_pos[:, :3] - truth[:, :3], axis=-1).max() < 1e-3
    assert np.abs(ref.qpos[:, :4] - q_star[:, :4]).max() < 1e-2
    assert np.abs(ref.qpos[:, 4:]).max() < 1e-3  # redundant wrist held straight
    assert ref.quality["elbow_flips"] == 0 and ref.quality["reachable_fraction"] == 1.0


def test_limits_hold_for_targets_outside_the_workspace(spec):
    """Arm folded 175 deg and pointing into the body: unreachable, limits still hold."""
    n, fps = 40, 30.0
    t = np.arange(n) / fps
    thorax = np.zeros((n, 3))
    shoulder = np.tile([0.0, -0.2, 0.0], (n, 1))
    elbow = shoulder + np.stack([0.05 * np.sin(t), 0.28 * np.ones(n), 0.02 * t], 1)  # toward medial
    wrist = elbow + np.stack([0.02 * np.ones(n), -0.25 * np.ones(n), 0.0 * t], 1)  # folded back
    motion = HumanMotion(
        points=np.stack([thorax, shoulder, elbow, wrist], 1),
        fps=fps,
        arm="right",
        source="far",
        source_format="test",
    )
    lo, hi = spec.joint_limits[:, 0], spec.joint_limits[:, 1]
    for mode, ov in (("improved", FAST), ("faithful", {"densify.upsample_frames": 100})):
        ref = retarget(motion, mode, overrides=ov)
        assert ref.quality["max_limit_violation_rad"] == 0.0
        assert np.all((ref.qpos >= lo) & (ref.qpos <= hi))
    assert ref.quality["wrist_error_m"]["max"] > 0.05  # really out of reach
    imp = retarget(motion, "improved", overrides=FAST)
    assert imp.quality["max_speed_ratio"] <= 1.0 + 1e-9
    assert imp.quality["reachable_fraction"] < 1.0


def test_deterministic(sample):
    m = short(sample, 40)
    a, b = retarget(m, "improved", overrides=FAST), retarget(m, "improved", overrides=FAST)
    for key in ("qpos", "qvel", "site_pos", "human_points", "source_time"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key
    assert a.quality == b.quality and a.settings == b.settings


def test_improved_on_real_sample_quality(sample):
    """The default pace (fastest): every limit kept, never faster than the person, the
    person's arm followed."""
    ref = retarget(short(sample, 60), "improved")
    q = ref.quality
    assert q["pace"] == "fastest" and q["timing_rule"] == "optimal"
    assert q["max_limit_violation_rad"] == 0.0 and q["max_speed_ratio"] <= 1.0 + 1e-9
    assert q["max_acc_ratio"] <= 1.0 + 1e-9
    assert q["segment_cosine"]["upper_arm"]["mean"] > 0.95
    assert q["wrist_error_reachable_m"]["mean"] < 0.02
    assert (
        1.0 <= q["time_scale"] <= 4.0
        and ref.settings["timing"]["time_scale_used"] == q["time_scale"]
    )
    assert q["slowdown"]["overall"] == q["time_scale"] and q["slowdown"]["min"] >= 0.99
    assert 0.8 < q["amplitude_kept_mean"] < 1.2
    step = np.diff(ref.source_time)
    assert ref.dt == 0.02 and step.min() >= 0.0 and step.max() <= 0.02 * (1 + 1e-6)
    assert np.isclose(ref.source_time[-1], (60 - 1) / sample.fps, atol=0.02)


def test_warped_time_grid_plays_each_stretch_at_its_slow_down_and_holds():
    from moim.retarget import timing

    dt = 0.02
    st, slow = timing.warped_time_grid([0.0], [3.0], 2.0, dt)
    np.testing.assert_allclose(st, timing.time_grid(101, 50.0, dt, 3.0), atol=1e-12)
    assert np.allclose(slow, 3.0)
    # real time for a second, then 4x slower: 50 + 200 rows
    st, slow = timing.warped_time_grid([0.0, 1.0, 1.0 + 1e-9, 2.0], [1.0, 1.0, 4.0, 4.0], 2.0, dt)
    assert len(st) == 251 and np.isclose(st[-1], 2.0)
    np.testing.assert_allclose(np.diff(st[:50]), dt)
    np.testing.assert_allclose(np.diff(st[60:]), dt / 4)
    # a 0.5 s hold at source time 1.0: the source stands still for 25 rows
    st, _ = timing.warped_time_grid([0.0], [1.0], 2.0, dt, holds=[(1.0, 0.5)])
    assert len(st) == 126 and np.isclose(st[-1], 2.0)
    assert 25 <= np.sum(np.abs(st - 1.0) < 1e-5) <= 26


def test_local_time_grid_slows_each_row_at_least_as_it_asks_and_eases():
    from moim.retarget import timing

    dt = 0.02
    t = np.arange(301) * dt  # a first pass at time scale 1: 6 s of source
    # only the middle is too fast: ratio[i] is the step from t[i - 1] to t[i], 2.90-3.08 s
    ratio = np.where((t > 2.9) & (t < 3.1), 6.0, 0.5)
    st, slow = timing.local_time_grid(t, ratio, 6.0, dt, 1.0, 0.25, 50.0)
    per_row = dt / np.diff(st)  # robot seconds per source second, row by row
    mid = (st[:-1] >= 2.9 - 1e-9) & (st[1:] <= 3.08 + 1e-9)
    assert per_row[mid].min() >= 6.0 * (1 - 1e-6)
    far = (st[:-1] < 2.3) | (st[:-1] > 3.7)
    np.testing.assert_allclose(per_row[far], 1.0)
    assert np.abs(np.diff(per_row)).max() < 0.5  # eased in and out, no step to 6x
    assert np.isclose(st[-1], 6.0) and slow.min() == 1.0 and np.isclose(slow.max(), 6.0)
    capped, _ = timing.local_time_grid(t, ratio, 6.0, dt, 1.0, 0.25, 4.0)
    assert (dt / np.diff(capped)).max() <= 4.0 * (1 + 1e-6) and len(capped) < len(st)


def test_the_fastest_pace_slows_only_the_fast_stretch(spec):
    """A slow swing with one quick flick of joint 1: the uniform rule plays the whole clip at
    the flick's slow-down, the local rule and the time-optimal retiming only the flick; all
    keep the speed limits and track the wrist."""
    fps = 50.0
    q = _smooth_q(spec, 300, fps)
    t = np.arange(300) / fps
    q[:, 0] += 0.6 * np.tanh((t - 3.0) / 0.1)  # ~6 rad/s at its peak, joint 1's limit ~1.5
    motion = _synthetic_motion(spec, q, fps)
    base = {**FAST, "smoothing.cutoff_hz": 0.0}
    uniform = retarget(motion, "improved", overrides={**base, "timing.rule": "uniform"})
    local = retarget(motion, "improved", overrides={**base, "timing.rule": "local"})
    optimal = retarget(motion, "improved", overrides=base)
    assert uniform.quality["time_scale"] > 3.0
    for ref in (local, optimal):
        assert ref.num_frames < 0.6 * uniform.num_frames
        assert np.isclose(ref.quality["time_scale_range"][0], 1.0)  # the swing: real time
        assert ref.quality["time_scale_range"][1] > 1.05  # the flick's second is slower
    assert optimal.quality["timing_rule"] == "optimal" and local.quality["timing_rule"] == "local"
    for ref in (uniform, local, optimal):
        assert ref.quality["max_speed_ratio"] <= 1.0 + 1e-9
        assert ref.quality["max_acc_ratio"] <= 1.0 + 1e-9
        assert ref.quality["wrist_error_m"]["max"] < 5e-3
    assert "(local 1-" in format_report(local.quality)
    assert "pace fastest: " in format_report(optimal.quality)


def test_bad_override_and_mode(sample):
    with pytest.raises(ConfigError, match="unknown config key"):
        retarget(short(sample, 10), "improved", overrides={"ik.nope": 1})
    with pytest.raises(ConfigError):
        retarget(short(sample, 10), "improved", overrides={"mode": "faithful"})
    with pytest.raises(Exception, match="known"):
        default_config("fancy")


# --- gaps, quality helpers -----------------------------------------------------------------


def test_short_gaps_filled_long_gaps_rejected():
    t = np.arange(30, dtype=float)
    x = np.stack([t, 0.1 * t**2, np.sin(0.2 * t)], 1)[:, None, :]
    y = x.copy()
    y[10:13] = np.nan
    filled, n = fill_gaps(y, 30.0, 0.5)
    assert n == 3 and np.isfinite(filled).all()
    assert np.abs(filled[10:13] - x[10:13]).max() < 1e-2
    y[5:25] = np.nan
    with pytest.raises(InputError, match="frames 5..24"):
        fill_gaps(y, 30.0, 0.5)


def test_quality_report_flags_violations_and_flips(spec):
    q = np.zeros((20, 7))
    q[10:, 3] = 1.0
    q[:10, 3] = -1.0  # a flip by a jump
    q[5, 1] = 2.5  # outside +-2.09
    sites = Kinematics(spec).sites(q)
    rep = quality_report(
        spec,
        q,
        0.02,
        site_pos=sites,
        human_points=np.concatenate([np.zeros((20, 1, 3)), sites[:, :3]], 1),
        driven=sites[:, 2],
        target=sites[:, 2],
    )
    assert rep["max_limit_violation_rad"] == pytest.approx(2.5 - spec.joint_limits[1, 1])
    assert rep["rows_outside_limits"] == 1 and rep["elbow_flips"] == 1
    assert rep["segment_cosine"]["forearm"]["mean"] == pytest.approx(1.0)
    assert elbow_flips(np.linspace(-1, 1, 200)[:, None] * np.ones((1, 7)), 0.5) == 0  # smooth pass


# --- files and the command line ---------------------------------------------------------------


def test_reference_for_another_robot_rejected(tmp_path, sample):
    ref = retarget(short(sample, 20), "improved", overrides=FAST)
    path = ref.save(tmp_path / "ref.npz")
    back = ReferenceMotion.load(path, robot="iiwa14")
    assert np.array_equal(back.qpos, ref.qpos) and back.quality == ref.quality
    with pytest.raises(InputError, match="not 'other_arm'"):
        ReferenceMotion.load(path, robot="other_arm")


def test_cli_writes_reference_with_settings(tmp_path, capsys):
    rec = np.load(H36M)["reconstruction"][:40]
    src = tmp_path / "clip.npz"
    np.savez(src, reconstruction=rec)
    out = tmp_path / "out.npz"
    rc = moim_main(
        [
            "retarget",
            str(src),
            "-o",
            str(out),
            "--fps",
            "25",
            "--set",
            "smoothing.cutoff_hz=4",
            "--set",
            "quality.compare_unsmoothed=false",
        ]
    )
    assert rc == 0 and out.exists()
    ref = ReferenceMotion.load(out, robot="iiwa14")
    assert ref.settings["smoothing"]["cutoff_hz"] == 4.0 and ref.mode == "improved"
    assert ref.source_time[-1] == pytest.approx(39 / 25, abs=0.03)
    assert "joint-limit violation max 0 rad" in capsys.readouterr().out


def _bad_inputs(tmp_path):
    rec = np.load(H36M)["reconstruction"][:40]
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    wrong_key = tmp_path / "wrong_key.npz"
    np.savez(wrong_key, poses=rec)
    wrong_shape = tmp_path / "wrong_shape.npz"
    np.savez(wrong_shape, reconstruction=rec[:, :12])
    nan_frames = tmp_path / "nan_frames.npz"
    r = rec.copy()
    r[5:35, 16] = np.nan
    np.savez(nan_frames, reconstruction=r)
    missing = tmp_path / "missing_arm.npz"
    r = rec.copy()
    r[:, 15] = np.nan
    np.savez(missing, reconstruction=r)
    unknown = tmp_path / "motion.xyz"
    unknown.write_text("1 2 3\n")
    return [
        (empty, "empty", []),
        (wrong_key, "cannot tell the format", []),
        (wrong_key, "no key 'reconstruction'", ["--format", "h36m"]),
        (wrong_shape, "shape", []),
        (nan_frames, "missing (NaN) in frames 5..34", []),
        (missing, "NaN in every frame", []),
        (unknown, "unknown file type", []),
        (empty, "unknown motion format", ["--format", "nope"]),
    ]


def test_cli_bad_inputs_write_nothing(tmp_path, capsys):
    for path, words, extra in _bad_inputs(tmp_path):
        out = tmp_path / f"out_{path.stem}.npz"
        rc = moim_main(["retarget", str(path), "-o", str(out), *extra])
        err = capsys.readouterr().err
        assert rc == 2, path
        assert words in err and (path.name in err or "format" in err), err
        assert not out.exists()
        assert not list(tmp_path.glob(f".out_{path.stem}*")), "temporary file left behind"


@pytest.mark.slow
def test_shipped_sample_reference_is_what_moim_retarget_makes():
    """data/samples/seed/sample_video_reference_improved.npz (the default reference of
    training and evaluation) must be regenerated when retargeting changes."""
    from moim.motion.reference import ReferenceMotion
    from moim.paths import SAMPLE_H36M, SAMPLES_DIR
    from moim.retarget import retarget
    from moim.sources import load_motion

    shipped = ReferenceMotion.load(SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz")
    fresh = retarget(load_motion(SAMPLE_H36M), mode="improved")
    assert fresh.num_frames == shipped.num_frames and fresh.dt == shipped.dt
    np.testing.assert_allclose(fresh.qpos, shipped.qpos, atol=1e-6)


def test_mounting_turns_the_targets_in_the_robot_frame(spec):
    """mounting.rotation_deg = [0, 0, 40]: the robot base turned 40 deg about joint 1's axis,
    so every target turns -40 deg about it and joint 1 follows; the default is the identity."""
    from scipy.spatial.transform import Rotation

    fps = 50.0
    motion = _synthetic_motion(spec, _smooth_q(spec, 60, fps), fps)
    base = {**FAST, "smoothing.cutoff_hz": 0.0, "timing.pace": "realtime", "timing.dt": 1 / fps}
    plain = retarget(motion, "improved", overrides=base)
    turned = retarget(motion, "improved", overrides={**base, "mounting.rotation_deg": [0, 0, 40]})
    back = Rotation.from_euler("z", -40, degrees=True).apply(plain.human_points.reshape(-1, 3))
    np.testing.assert_allclose(turned.human_points.reshape(-1, 3), back, atol=1e-9)
    assert plain.quality["mounting_rotation_deg"] == [0.0, 0.0, 0.0]
    assert turned.quality["mounting_rotation_deg"] == [0.0, 0.0, 40.0]
    shift = turned.qpos[:, 0] - plain.qpos[:, 0] + np.radians(40)
    assert np.abs(shift).max() < 1e-2 and np.median(np.abs(shift)) < 1e-3
    with pytest.raises(ConfigError, match="mounting.rotation_deg must be three numbers"):
        retarget(motion, "improved", overrides={"mounting.rotation_deg": [0, 90]})
