"""Joint trajectories for a robot's own controller: sampling, limit checks, CSV and ROS 2 YAML.

A :class:`JointTrajectory` is a fixed-rate sampling from t = 0 s of joint angles q [rad]
with velocities qd [rad/s] and accelerations qdd [rad/s^2] taken as finite differences of
those samples (central; the second difference for qdd), i.e. what a controller that streams
the positions at that rate asks of the joints. A source at another rate is resampled by a
cubic spline through its rows (scipy ``CubicSpline``, not-a-knot ends).

:func:`check_limits` compares it with the robot's position, velocity, acceleration
(``robot.json``) and torque limits, torques by MuJoCo inverse dynamics of the robot's MJCF
(gravity, inertia with the servos' armature, joint damping; no contacts or joint-limit
forces). :func:`fit_to_limits` moves a trajectory that breaks them by the least squared
amount that keeps them with a margin (one sparse QP per joint, Clarabel).

Files (:func:`write`): ``trajectory.csv`` (``time_s``, then ``q_<joint>_rad`` for every
joint, ``qd_<joint>_rad_s``, ``qdd_<joint>_rad_s2``), ``trajectory.yaml`` (a ROS 2
``trajectory_msgs/msg/JointTrajectory`` message) and ``limits.json`` (the check, the margins
and where the trajectory came from).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from moim.errors import InputError
from moim.io import atomic_write, write_json
from moim.robots.registry import RobotSpec

KINDS = ("position", "velocity", "acceleration", "torque")
UNITS = {"position": "rad", "velocity": "rad/s", "acceleration": "rad/s^2", "torque": "N m"}
TOLERANCE = 1e-9  # relative (absolute [rad] for positions): beyond it a value breaks a limit
FIT_FRACTION = 0.98  # fit_to_limits keeps velocities and accelerations below this share...
FIT_POSITION_MARGIN_RAD = 0.01  # ... and positions this far inside the joint range


@dataclass
class JointTrajectory:
    """Samples at a fixed rate from t = 0; see the module docstring. Arrays (T, J)."""

    joint_names: tuple[str, ...]
    time: np.ndarray  # (T,) [s]
    q: np.ndarray  # [rad]
    qd: np.ndarray  # [rad/s]
    qdd: np.ndarray  # [rad/s^2]

    @classmethod
    def from_positions(cls, q: np.ndarray, dt: float, joint_names) -> JointTrajectory:
        """Positions (T, J) [rad] every ``dt`` [s]; velocities and accelerations by finite
        differences (:func:`derivatives`)."""
        q = np.asarray(q, np.float64)
        qd, qdd = derivatives(q, dt)
        return cls(tuple(joint_names), np.arange(len(q)) * float(dt), q, qd, qdd)

    @property
    def num_rows(self) -> int:
        return int(self.q.shape[0])

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return float(self.time[1] - self.time[0])


def derivatives(q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """qd = central differences (one-sided at the ends) [rad/s]; qdd = second differences
    (q[t+1] - 2 q[t] + q[t-1]) / dt^2, the end rows repeating their neighbours [rad/s^2]."""
    qd = np.gradient(q, dt, axis=0)
    qdd = np.empty_like(q)
    qdd[1:-1] = (q[2:] - 2.0 * q[1:-1] + q[:-2]) / dt**2
    qdd[0], qdd[-1] = qdd[1], qdd[-2]
    return qd, qdd


def resample(q: np.ndarray, dt: float, rate_hz: float) -> np.ndarray:
    """Cubic spline through rows (T, J) every ``dt`` [s], sampled at ``rate_hz`` from t = 0 to
    the last row (inclusive when it falls on the new grid)."""
    from scipy.interpolate import CubicSpline

    t = np.arange(len(q)) * dt
    step = 1.0 / float(rate_hz)
    n = int(np.floor(t[-1] / step + 1e-9)) + 1
    return CubicSpline(t, q, axis=0)(np.arange(n) * step)


# ---- sources --------------------------------------------------------------------------------


@dataclass
class Source:
    """Joint angles read from a moim file: a reference motion or a rollout."""

    path: Path
    kind: str  # "reference" (moim.reference_motion) or "rollout" (moim.rollout)
    robot: RobotSpec
    dt: float  # [s]
    q: np.ndarray  # (T, J) [rad]
    meta: dict[str, Any] = field(default_factory=dict)


def load_source(path: str | Path, robot: str | None = None) -> Source:
    """A reference (its ``qpos``) or a rollout (the robot's ``qpos``) ``.npz``; ``robot``
    names a rollout's robot (rollouts do not record it; default iiwa14)."""
    from moim.io import read_npz
    from moim.robots import get_robot

    path = Path(path)
    fmt = str(read_npz(path).get("format", ""))
    if fmt == "moim.reference_motion":
        from moim.motion.reference import ReferenceMotion

        ref = ReferenceMotion.load(path, robot=robot)
        spec = get_robot(ref.robot)
        if tuple(ref.joint_names) != spec.joints:
            raise InputError(path, f"joints {list(ref.joint_names)} are not {spec.name}'s")
        meta = {"mode": ref.mode, "source": ref.source}
        return Source(path, "reference", spec, float(ref.dt), np.asarray(ref.qpos), meta)
    if fmt == "moim.rollout":
        from moim.motion.rollout import Rollout

        r = Rollout.load(path)
        spec = get_robot(robot or "iiwa14")
        if r.qpos.shape[1] != spec.num_joints:
            raise InputError(
                path,
                f"rollout has {r.qpos.shape[1]} joints, robot {spec.name} has "
                f"{spec.num_joints}; name the robot with --robot",
            )
        return Source(path, "rollout", spec, float(r.dt), r.qpos, dict(r.meta))
    raise InputError(
        path, f"format {fmt or '(none)'!r}: expected a moim.reference_motion or moim.rollout file"
    )


def trajectory_of(source: Source, rate_hz: float | None = None) -> JointTrajectory:
    """The source's joint angles at its own rate, or cubic-resampled at ``rate_hz``."""
    q, dt = source.q, source.dt
    if rate_hz is not None:
        if not 0 < rate_hz < np.inf:
            raise InputError(None, f"--rate must be a positive number of Hz, got {rate_hz}")
        q, dt = resample(q, dt, rate_hz), 1.0 / float(rate_hz)
    if len(q) < 3:
        raise InputError(source.path, f"{len(q)} rows at {1 / dt:g} Hz; at least 3 are needed")
    return JointTrajectory.from_positions(q, dt, source.robot.joints)


# ---- limits ---------------------------------------------------------------------------------


def inverse_dynamics(traj: JointTrajectory, spec: RobotSpec) -> np.ndarray:
    """Joint torques (T, J) [N m] the trajectory needs: MuJoCo ``mj_inverse`` on the robot's
    MJCF with constraints (contacts, joint limits) off."""
    import mujoco

    model = spec.load_model("robot")
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    data = mujoco.MjData(model)
    qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in spec.joints])
    dadr = np.array([model.jnt_dofadr[model.joint(j).id] for j in spec.joints])
    tau = np.empty_like(traj.q)
    for t in range(traj.num_rows):
        data.qpos[qadr], data.qvel[dadr], data.qacc[dadr] = traj.q[t], traj.qd[t], traj.qdd[t]
        mujoco.mj_inverse(model, data)
        tau[t] = data.qfrc_inverse[dadr]
    return tau


@dataclass
class LimitCheck:
    """One kind of limit over a trajectory. Per joint (J,): ``peak`` the largest |value|
    (positions: the angle nearest a limit), ``peak_row`` its row, ``usage`` peak / limit
    (positions: share of the half-range used from the centre), ``margin`` limit - peak in
    the unit (positions: distance to the nearer limit [rad]), ``rows_over`` rows past it."""

    kind: str
    limit: np.ndarray  # (J,) or, for positions, (J, 2)
    peak: np.ndarray
    peak_row: np.ndarray
    usage: np.ndarray
    margin: np.ndarray
    rows_over: np.ndarray
    over: np.ndarray = field(repr=False)  # (T, J) bool: past the limit

    @property
    def ok(self) -> bool:
        return not self.rows_over.any()

    @property
    def unit(self) -> str:
        return UNITS[self.kind]

    def first_violation(self) -> tuple[int, int] | None:
        """(row, joint) of the earliest row past the limit, None if none."""
        if not self.over.any():
            return None
        row = int(np.argmax(self.over.any(axis=1)))
        return row, int(np.argmax(self.over[row]))


def _check(kind: str, values: np.ndarray, limit: np.ndarray) -> LimitCheck:
    if kind == "position":
        lo, hi = limit.T
        dist = np.minimum(values - lo, hi - values)  # (T, J), < 0 past a limit
        row = np.argmin(dist, axis=0)
        peak = values[row, np.arange(values.shape[1])]
        half, mid = (hi - lo) / 2.0, (hi + lo) / 2.0
        over = dist < -TOLERANCE
        return LimitCheck(
            kind, limit, peak, row, np.abs(peak - mid) / half, dist.min(0), over.sum(0), over
        )
    mag = np.abs(values)
    row = np.argmax(mag, axis=0)
    peak = mag.max(axis=0)
    over = mag > limit * (1.0 + TOLERANCE)
    return LimitCheck(kind, limit, peak, row, peak / limit, limit - peak, over.sum(0), over)


def check_limits(
    traj: JointTrajectory, spec: RobotSpec, torque: np.ndarray | None = None
) -> dict[str, LimitCheck]:
    """Every limit kind the robot has (acceleration only where robot.json gives it); torques
    by :func:`inverse_dynamics` unless given."""
    tau = inverse_dynamics(traj, spec) if torque is None else torque
    checks = {
        "position": _check("position", traj.q, np.asarray(spec.joint_limits, float)),
        "velocity": _check("velocity", traj.qd, np.asarray(spec.velocity_limits, float)),
        "torque": _check("torque", tau, np.asarray(spec.torque_limits, float)),
    }
    if spec.acceleration_limits is not None:
        checks["acceleration"] = _check("acceleration", traj.qdd, spec.acceleration_limits)
    return {k: checks[k] for k in KINDS if k in checks}


def describe_violations(
    traj: JointTrajectory, checks: dict[str, LimitCheck], values: dict[str, np.ndarray]
) -> list[str]:
    """One line per broken kind: its first row and joint, the value, the limit, how many rows."""
    lines = []
    for kind, c in checks.items():
        first = c.first_violation()
        if first is None:
            continue
        row, j = first
        v = float(values[kind][row, j])
        name = traj.joint_names[j]
        if kind == "position":
            lo, hi = c.limit[j]
            where = f"{v:.4f} rad, outside [{lo:.4f}, {hi:.4f}]"
        else:
            where = f"{v:.4g} {c.unit}, limit {c.limit[j]:.4g} ({abs(v) / c.limit[j]:.0%})"
        lines.append(
            f"{kind}: row {row} (t = {traj.time[row]:.3f} s), {name} at {where}; "
            f"{int(c.rows_over.sum())} joint-rows past the limit"
        )
    return lines


def margins_table(traj: JointTrajectory, checks: dict[str, LimitCheck]) -> list[str]:
    """The margins, one line per kind: per joint the share of the limit used (positions: of
    the half-range from the centre) and the smallest margin with its joint and row."""
    names = traj.joint_names
    head = f"{'limit':<22}" + "".join(f"{n:>9}" for n in names) + "   smallest margin"
    lines = [head]
    for kind, c in checks.items():
        j = int(np.argmin(c.margin) if kind == "position" else np.argmax(c.usage))
        row = int(c.peak_row[j])
        unit = c.unit
        cells = "".join(f"{u:>8.1%} " for u in c.usage)
        lines.append(
            f"{kind + ' [' + unit + ']':<22}{cells}  {c.margin[j]:.4g} {unit} "
            f"({names[j]}, t = {traj.time[row]:.3f} s)"
        )
    return lines


def checks_json(traj: JointTrajectory, checks: dict[str, LimitCheck]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for kind, c in checks.items():
        out[kind] = {
            "unit": c.unit,
            "ok": c.ok,
            "limit": c.limit.tolist(),
            "peak": c.peak.tolist(),
            "peak_time_s": [float(traj.time[r]) for r in c.peak_row],
            "usage": c.usage.tolist(),
            "margin": c.margin.tolist(),
            "rows_over": c.rows_over.astype(int).tolist(),
        }
    out["definitions"] = {
        "peak": "largest |value| per joint (position: the angle nearest a limit)",
        "usage": "peak / limit (position: |angle - range centre| / half-range)",
        "margin": "limit - peak in the unit (position: distance to the nearer limit [rad])",
        "velocity, acceleration": "finite differences of the written positions at their rate",
        "torque": "MuJoCo inverse dynamics of the robot MJCF (gravity, inertia incl. servo "
        "armature, joint damping; no contacts or joint-limit forces)",
    }
    return out


# ---- fitting inside the limits ---------------------------------------------------------------


def fit_to_limits(
    traj: JointTrajectory,
    spec: RobotSpec,
    fraction: float = FIT_FRACTION,
    position_margin_rad: float = FIT_POSITION_MARGIN_RAD,
) -> tuple[JointTrajectory, dict[str, Any]]:
    """The nearest trajectory (least squares in q, per joint) whose positions stay
    ``position_margin_rad`` inside the joint range and whose finite-difference velocities
    and accelerations stay below ``fraction`` of the limits; joints already inside are kept.
    Torques are not part of the fit (check them after). Returns it and the deviations."""
    q = traj.q.copy()
    dt = traj.dt
    lo, hi = (
        spec.joint_limits[:, 0] + position_margin_rad,
        spec.joint_limits[:, 1] - position_margin_rad,
    )
    v = fraction * spec.velocity_limits
    a = fraction * (
        spec.acceleration_limits
        if spec.acceleration_limits is not None
        else np.full(spec.num_joints, np.inf)
    )
    fitted = []
    for j in range(spec.num_joints):
        qj, slack = traj.q[:, j], 1.0 + 1e-6  # a fitted joint is inside to solver precision
        inside = bool((qj >= lo[j]).all() and (qj <= hi[j]).all())
        inside &= bool((np.abs(np.diff(qj)) <= slack * v[j] * dt).all())
        inside &= bool((np.abs(traj.qdd[:, j]) <= slack * a[j]).all())
        if inside:
            continue
        q[:, j] = _fit_joint(qj, dt, lo[j], hi[j], v[j], a[j], spec.joints[j])
        fitted.append(spec.joints[j])
    out = JointTrajectory.from_positions(q, dt, traj.joint_names)
    from moim.robots.kinematics import Kinematics

    fk = Kinematics(spec)
    ee_dev = np.linalg.norm(fk.sites(out.q)[:, 3] - fk.sites(traj.q)[:, 3], axis=-1)
    info = {
        "method": "least squares in q per joint (Clarabel QP) with finite-difference limits",
        "fraction_of_velocity_and_acceleration_limits": fraction,
        "position_margin_rad": position_margin_rad,
        "joints_moved": fitted,
        "max_joint_deviation_rad": np.abs(out.q - traj.q).max(axis=0).tolist(),
        "max_ee_deviation_m": float(ee_dev.max()),
        "mean_ee_deviation_m": float(ee_dev.mean()),
    }
    return out, info


def _fit_joint(
    y: np.ndarray, dt: float, lo: float, hi: float, v: float, a: float, name: str
) -> np.ndarray:
    """argmin |x - y|^2 s.t. lo <= x <= hi, |x[t+1] - x[t]| <= v dt,
    |x[t+1] - 2 x[t] + x[t-1]| <= a dt^2 (one joint, T rows)."""
    import clarabel
    import scipy.sparse as sp

    n = len(y)
    eye = sp.identity(n, format="csc")
    d1 = sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n), format="csc")
    d2 = sp.diags(
        [np.ones(n - 2), -2.0 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2], shape=(n - 2, n)
    )
    rows = [eye, -eye, d1, -d1]
    bounds = [np.full(n, hi), np.full(n, -lo), np.full(2 * (n - 1), v * dt)]
    if np.isfinite(a):
        rows += [d2, -d2]
        bounds.append(np.full(2 * (n - 2), a * dt * dt))
    big_a = sp.vstack(rows, format="csc")
    b = np.concatenate(bounds)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(
        2.0 * eye, -2.0 * y, big_a, b, [clarabel.NonnegativeConeT(big_a.shape[0])], settings
    )
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise InputError(None, f"fitting {name} inside its limits failed: solver {sol.status}")
    # interior-point solutions sit ~1e-9 inside their bounds; clip the positions exactly
    return np.clip(np.asarray(sol.x), lo, hi)


# ---- files ----------------------------------------------------------------------------------


def csv_header(joint_names) -> list[str]:
    cols = ["time_s"]
    for prefix, unit in (("q", "rad"), ("qd", "rad_s"), ("qdd", "rad_s2")):
        cols += [f"{prefix}_{n}_{unit}" for n in joint_names]
    return cols


def write_csv(path: Path, traj: JointTrajectory) -> Path:
    """``time_s``, q per joint, qd per joint, qdd per joint; 17 significant digits (exact)."""
    table = np.column_stack([traj.time, traj.q, traj.qd, traj.qdd])

    def write(p: Path) -> None:
        with open(p, "w", newline="") as f:
            f.write(",".join(csv_header(traj.joint_names)) + "\n")
            np.savetxt(f, table, fmt="%.17g", delimiter=",")

    return atomic_write(path, write)


def read_csv(path: str | Path) -> JointTrajectory:
    """A ``trajectory.csv`` written by :func:`write_csv`."""
    path = Path(path)
    with open(path, newline="") as f:
        header = next(csv.reader(f))
    j = (len(header) - 1) // 3
    names = [c[len("q_") : -len("_rad")] for c in header[1 : 1 + j]]
    if header != csv_header(names):
        raise InputError(path, "not a moim trajectory.csv (unexpected header)")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return JointTrajectory(
        tuple(names),
        data[:, 0],
        data[:, 1 : 1 + j],
        data[:, 1 + j : 1 + 2 * j],
        data[:, 1 + 2 * j :],
    )


def write_yaml(path: Path, traj: JointTrajectory, comment: str = "") -> Path:
    """The trajectory as a ROS 2 ``trajectory_msgs/msg/JointTrajectory`` message in YAML
    (header stamp 0 = "start now", ``effort`` empty, ``time_from_start`` as sec + nanosec).

    Written line by line, each point's numbers as JSON flow sequences (JSON is YAML's flow
    syntax; floats in Python's shortest exact form): PyYAML's emitter takes ~0.6 ms a point,
    8 s for the bundled sample at 50 Hz. :func:`read_yaml` (PyYAML) reads it back exactly."""
    import json

    dumps = json.dumps
    lines = [
        "# trajectory_msgs/msg/JointTrajectory (ROS 2)" + (f"; {comment}" if comment else ""),
        "header:",
        "  stamp: {sec: 0, nanosec: 0}",
        "  frame_id: ''",
        f"joint_names: {dumps(list(traj.joint_names))}",
        "points:",
    ]
    ns = np.round(traj.time * 1e9).astype(np.int64)
    for t in range(traj.num_rows):
        sec, nsec = divmod(int(ns[t]), 1_000_000_000)
        lines += [
            f"- positions: {dumps(traj.q[t].tolist())}",
            f"  velocities: {dumps(traj.qd[t].tolist())}",
            f"  accelerations: {dumps(traj.qdd[t].tolist())}",
            "  effort: []",
            f"  time_from_start: {{sec: {sec}, nanosec: {nsec}}}",
        ]
    return atomic_write(path, lambda p: p.write_text("\n".join(lines) + "\n"))


def read_yaml(path: str | Path) -> JointTrajectory:
    """A ``trajectory.yaml`` written by :func:`write_yaml` (or any JointTrajectory YAML with
    positions, velocities and accelerations in every point)."""
    import yaml

    path = Path(path)
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        msg = yaml.load(path.read_text(), Loader=loader)
        pts = msg["points"]
        time = np.array(
            [p["time_from_start"]["sec"] + p["time_from_start"]["nanosec"] * 1e-9 for p in pts]
        )
        arrays = [
            np.array([p[k] for p in pts], np.float64)
            for k in ("positions", "velocities", "accelerations")
        ]
        return JointTrajectory(tuple(msg["joint_names"]), time, *arrays)
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as e:
        raise InputError(path, f"not a JointTrajectory YAML ({type(e).__name__}: {e})") from None


def write(out: Path, traj: JointTrajectory, report: dict[str, Any]) -> list[Path]:
    """``trajectory.csv``, ``trajectory.yaml`` and ``limits.json`` into folder ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    comment = f"{traj.num_rows} points at {1 / traj.dt:g} Hz, written by moim export"
    return [
        write_csv(out / "trajectory.csv", traj),
        write_yaml(out / "trajectory.yaml", traj, comment),
        write_json(out / "limits.json", report),
    ]
