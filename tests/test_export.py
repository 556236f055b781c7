"""moim export of trajectories: exact reload, resampling, the limit checks and their refusals,
the fit inside the limits, on the bundled sample (a real retargeted motion)."""

from __future__ import annotations

import json

import numpy as np
from conftest import SAMPLE, reference_slice, sharpest_window

from moim.cli import main
from moim.export import trajectory as T
from moim.motion.reference import ReferenceMotion
from moim.motion.rollout import Rollout
from moim.robots import get_robot

SPEC = get_robot("iiwa14")


def _saved(ref: ReferenceMotion, tmp_path, name="ref.npz"):
    return ref.save(tmp_path / name)


def test_exported_trajectory_reloads_to_the_same_numbers(tmp_path, capsys):
    src = _saved(reference_slice(100, 400), tmp_path)
    out = tmp_path / "out"
    assert main(["export", str(src), "-o", str(out)]) == 0
    want = T.trajectory_of(T.load_source(src))
    got_csv, got_yaml = T.read_csv(out / "trajectory.csv"), T.read_yaml(out / "trajectory.yaml")
    for got in (got_csv, got_yaml):
        assert got.joint_names == SPEC.joints
        for k in ("q", "qd", "qdd"):
            np.testing.assert_array_equal(getattr(got, k), getattr(want, k))
    np.testing.assert_array_equal(got_csv.time, want.time)
    np.testing.assert_allclose(got_yaml.time, want.time, atol=1e-9)  # sec + nanosec
    np.testing.assert_array_equal(want.q, reference_slice(100, 400).qpos)  # native rate: rows
    report = json.loads((out / "limits.json").read_text())
    assert report["within_limits"] and not report["forced"]
    assert set(report["limits"]) >= {"position", "velocity", "acceleration", "torque"}
    printed = capsys.readouterr().out
    assert "velocity [rad/s]" in printed and "smallest margin" in printed


def test_ros_message_layout(tmp_path):
    import yaml

    traj = T.JointTrajectory.from_positions(np.zeros((3, 7)), 0.002, SPEC.joints)
    msg = yaml.safe_load(T.write_yaml(tmp_path / "t.yaml", traj).read_text())
    assert list(msg) == ["header", "joint_names", "points"]
    assert msg["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}
    assert msg["points"][2]["time_from_start"] == {"sec": 0, "nanosec": 4_000_000}
    assert set(msg["points"][0]) == {
        "positions", "velocities", "accelerations", "effort", "time_from_start"
    }  # fmt: skip


def test_resampling_keeps_the_rows(tmp_path):
    """--rate 500 on a 50 Hz reference: every 10th sample is a source row (--force: a
    sample at its fastest pace runs at its limits, which the spline between rows may pass
    by a fraction of a percent)."""
    ref = reference_slice(100, 400)
    src = _saved(ref, tmp_path)
    out = tmp_path / "out"
    assert main(["export", str(src), "-o", str(out), "--rate", "500", "--force"]) == 0
    got = T.read_csv(out / "trajectory.csv")
    assert got.num_rows == (ref.num_frames - 1) * 10 + 1
    np.testing.assert_allclose(got.time[1] - got.time[0], 0.002)
    np.testing.assert_allclose(got.q[::10], ref.qpos, atol=1e-12)


def _first_over(values: np.ndarray, limit: np.ndarray) -> tuple[int, int]:
    """(row, joint) of the earliest |value| past its limit, by plain NumPy."""
    over = np.abs(values) > limit
    row = int(np.flatnonzero(over.any(axis=1))[0])
    return row, int(np.flatnonzero(over[row])[0])


def test_a_trajectory_past_a_limit_is_refused(tmp_path, capsys):
    """The sample's sharpest 2 s played 3x as fast break the speed and acceleration limits:
    refused naming the first row and joint of each, nothing written; --force writes it and
    records why."""
    ref = reference_slice(*sharpest_window(100), time_scale=3.0)
    src = _saved(ref, tmp_path)
    q, dt = ref.qpos, ref.dt
    speed_row, speed_joint = _first_over(np.gradient(q, dt, axis=0), SPEC.velocity_limits)
    acc = np.zeros_like(q)
    acc[1:-1] = np.diff(q, 2, axis=0) / dt**2
    acc[0], acc[-1] = acc[1], acc[-2]
    acc_row, acc_joint = _first_over(acc, SPEC.acceleration_limits)
    out = tmp_path / "out"
    assert main(["export", str(src), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "breaks the robot's limits" in err and "--fit-limits" in err and "--force" in err
    assert (
        f"velocity: row {speed_row} (t = {speed_row * dt:.3f} s), {SPEC.joints[speed_joint]} at"
        in err
    )
    assert (
        f"acceleration: row {acc_row} (t = {acc_row * dt:.3f} s), {SPEC.joints[acc_joint]} at"
        in err
    )
    assert not out.exists()
    assert main(["export", str(src), "-o", str(out), "--force"]) == 0
    report = json.loads((out / "limits.json").read_text())
    assert report["forced"] and not report["within_limits"]
    assert not report["limits"]["velocity"]["ok"] and not report["limits"]["acceleration"]["ok"]
    assert "past a limit" in capsys.readouterr().err


def test_fit_brings_a_trajectory_inside_the_limits(tmp_path, capsys):
    """The sharpest 2 s at 1.5x speed: --fit-limits moves it the least inside the limits."""
    ref = reference_slice(*sharpest_window(100), time_scale=1.5)
    src = _saved(ref, tmp_path)
    out = tmp_path / "out"
    assert main(["export", str(src), "-o", str(out)]) == 2
    capsys.readouterr()
    assert main(["export", str(src), "-o", str(out), "--fit-limits"]) == 0
    got = T.read_csv(out / "trajectory.csv")
    checks = T.check_limits(got, SPEC)
    assert all(c.ok for c in checks.values())
    assert checks["acceleration"].usage.max() <= T.FIT_FRACTION + 1e-6
    assert checks["velocity"].usage.max() <= T.FIT_FRACTION + 1e-6
    report = json.loads((out / "limits.json").read_text())
    assert report["within_limits"] and report["fit"]["joints_moved"]
    dev = np.abs(got.q - ref.qpos).max(axis=0)
    np.testing.assert_allclose(dev, report["fit"]["max_joint_deviation_rad"], atol=1e-12)
    kept = [j for j, n in enumerate(SPEC.joints) if n not in report["fit"]["joints_moved"]]
    np.testing.assert_array_equal(got.q[:, kept], ref.qpos[:, kept])
    assert "fitted inside the limits" in capsys.readouterr().out


def test_fit_keeps_what_is_inside():
    """Fitting a fitted trajectory moves nothing (joints inside the limits are kept)."""
    ref = reference_slice(*sharpest_window(100), time_scale=1.5)
    traj = T.trajectory_of(T.Source(SAMPLE, "reference", SPEC, ref.dt, ref.qpos))
    fitted, first = T.fit_to_limits(traj, SPEC)
    again, info = T.fit_to_limits(fitted, SPEC)
    assert first["joints_moved"] and info["joints_moved"] == []
    np.testing.assert_array_equal(again.q, fitted.q)


def test_inverse_dynamics_holds_gravity():
    """At rest, the torques are gravity's: joint 2 of the arm held out horizontally carries
    the most, joint 1 (vertical) none."""
    q = np.zeros((3, 7))
    q[:, 1] = np.pi / 2
    tau = T.inverse_dynamics(T.JointTrajectory.from_positions(q, 0.02, SPEC.joints), SPEC)
    assert 50 < abs(tau[1, 1]) < 320 and np.abs(tau[1, [0, 6]]).max() < 1e-6  # vertical axis 1


def test_rollout_source_and_bad_inputs(tmp_path, capsys):
    ref = reference_slice(100, 160)
    n = ref.num_frames
    r = Rollout(
        dt=ref.dt, qpos=ref.qpos, qvel=ref.qvel, torque=np.zeros((n, 7)),
        torque_limit=SPEC.torque_limits, site_pos=ref.site_pos, link_pos=np.zeros((n, 7, 3)),
        ref_qpos=ref.qpos, ref_qvel=ref.qvel, ref_site_pos=ref.site_pos,
        ref_link_pos=np.zeros((n, 7, 3)),
    )  # fmt: skip
    src = r.save(tmp_path / "rollout.npz")
    out = tmp_path / "out"
    names = ",".join(f"A{i}" for i in range(1, 8))
    assert main(["export", str(src), "-o", str(out), "--joint-names", names]) == 0
    assert T.read_yaml(out / "trajectory.yaml").joint_names[0] == "A1"
    assert json.loads((out / "limits.json").read_text())["source"]["kind"] == "rollout"
    assert main(["export", str(src), "-o", str(out), "--joint-names", "A1,A2"]) == 2
    assert "--joint-names needs 7 distinct names" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    np.savez(bad, format="something.else")
    assert main(["export", str(bad), "-o", str(out)]) == 2
    assert "expected a moim.reference_motion or moim.rollout file" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "missing.npz"), "-o", str(out)]) == 2
    assert main(["export", str(src), "-o", str(out), "--rate", "0"]) == 2
    assert "--rate must be a positive number" in capsys.readouterr().err


def test_policy_export_refuses_trajectory_options(tmp_path, capsys):
    from conftest import SHIPPED

    assert main(["export", str(SHIPPED), "-o", str(tmp_path / "p"), "--rate", "500"]) == 2
    assert "--rate: for trajectories" in capsys.readouterr().err
