"""Retiming a joint path under the robot's velocity, acceleration and jerk limits.

Two libraries, each where it fits (BENCHMARKS.md, "Pace"):

* :func:`time_optimal` (toppra 0.6.10, time-optimal path parametrisation by reachability
  analysis): the geometric path the IK made stays exactly as it is and only its timing
  changes. Every stretch plays as fast as every joint's speed and acceleration limits allow,
  and never faster than the person (the path's source time is one more coordinate, with a
  speed limit of 1 source second per robot second). This is ``--pace fastest``.
* :func:`limit_filter` (ruckig 0.19.4, jerk-limited online trajectory generation): the timing
  is fixed (the person's clock, or a fixed slow-down) and the path has to give. Each control
  period ruckig moves from the robot's state toward the path's next row as fast as the
  limits allow, so the robot lags where the path is too fast and follows exactly elsewhere.
  This is ``--pace realtime`` and ``--pace xF``.

toppra cannot bound jerk; ruckig cannot retime a path without leaving it (its waypoint
following is not in the open-source version). At moim's 50 Hz rows, a change of acceleration
within the limits over one row stays below the Panda's published jerk limits (15 rad/s^2 /
0.02 s = 750 rad/s^3 against 3750-10000), so the time-optimal timing keeps them too; the
quality report checks every limit on the final rows by finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The source-time coordinate's acceleration bound [1/s]: it never binds (its speed is
# bounded to 1 and the joints' limits decide), but toppra needs a finite box for every
# coordinate.
_SOURCE_ACC = 1e3
# Near a position limit the guard keeps the speed toward it at what this share of the
# acceleration limit can still stop.
_BRAKE_SHARE = 0.9
# The smallest speed bound given to ruckig at a position limit [rad/s] (it needs one > 0).
_MIN_SPEED = 1e-6
# Gridpoints of the reachability analysis per knot of the path.
_GRID_PER_KNOT = 4


@dataclass(frozen=True)
class Retimed:
    """A path played in robot time: per output row ``k`` (robot time ``k * dt``) the joint
    angles ``q`` (N, J) [rad], the source time ``source_time`` (N,) [s] shown, and the
    ``slowdown`` (N,) there [robot s / source s] (inf where the source stands still)."""

    q: np.ndarray
    source_time: np.ndarray
    slowdown: np.ndarray


def time_optimal(
    q: np.ndarray,
    source_time: np.ndarray,
    dt: float,
    velocity_limits: np.ndarray,
    acceleration_limits: np.ndarray | None,
) -> Retimed:
    """The fastest timing of the path ``q`` (M, J) [rad] given at ``source_time`` (M,) [s]
    (increasing) that keeps ``|dq/dt| <= velocity_limits`` (J,) [rad/s] and ``|d2q/dt2| <=
    acceleration_limits`` (J,) [rad/s^2] (None: speed limits alone) and plays no stretch
    faster than the source; starts and ends at rest. Sampled every ``dt`` [s] of robot time.
    """
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    toppra.setup_logging("WARNING")
    q = np.asarray(q, np.float64)
    st = np.asarray(source_time, np.float64)
    if st.size < 2 or q.shape[0] != st.size:
        raise ValueError(
            f"need >= 2 path rows with one source time each, got {q.shape}, {st.shape}"
        )
    j = q.shape[1]
    vmax = np.append(np.asarray(velocity_limits, np.float64), 1.0)
    way = np.column_stack([q, st])
    path = toppra.SplineInterpolator(st, way)
    limits = [constraint.JointVelocityConstraint(np.column_stack([-vmax, vmax]))]
    if acceleration_limits is not None:
        amax = np.append(np.asarray(acceleration_limits, np.float64), _SOURCE_ACC)
        limits.append(constraint.JointAccelerationConstraint(np.column_stack([-amax, amax])))
    grid = np.linspace(st[0], st[-1], _GRID_PER_KNOT * (st.size - 1) + 1)
    solver = algo.TOPPRA(limits, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    traj = solver.compute_trajectory(0.0, 0.0)
    if traj is None:
        raise RuntimeError("toppra found no timing of the path within the joint limits")
    rows = int(np.floor(traj.duration / dt + 1e-9)) + 1
    t = np.minimum(np.arange(rows) * dt, traj.duration)
    out = np.asarray(traj(t))
    speed = np.asarray(traj(t, 1))[:, j]  # d source / d robot time
    source = np.clip(out[:, j], st[0], st[-1])
    slowdown = np.divide(1.0, speed, out=np.full(rows, np.inf), where=speed > 1e-9)
    return Retimed(q=out[:, :j], source_time=source, slowdown=slowdown)


def limit_filter(
    q: np.ndarray,
    dt: float,
    velocity_limits: np.ndarray,
    acceleration_limits: np.ndarray | None,
    jerk_limits: np.ndarray | None = None,
    position_limits: np.ndarray | None = None,
) -> np.ndarray:
    """``q`` (N, J) [rad], one row per ``dt`` [s], as the robot can follow it (N, J).

    Row 0 is kept, moving at its central-difference velocity within the speed limits (at
    rest for one row); then each row is one control period of ruckig's time-optimal
    move from the robot's state to the next row of ``q`` and its central-difference
    velocity, taking at least ``dt`` (so a path within the limits is followed exactly) and
    keeping speed, acceleration (None: unbounded) and jerk (None: unbounded) limits.

    ``position_limits`` (J, 2) [rad]: ruckig's open-source version has no position limits,
    so near one the speed toward it is bounded by what the acceleration limit can still
    stop, ``sqrt(2 a d)`` at distance ``d``, and a row left past it is clipped.
    """
    from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError

    q = np.asarray(q, np.float64)
    n, j = q.shape
    vmax = np.asarray(velocity_limits, np.float64)
    inf = np.full(j, np.inf)
    otg = Ruckig(j, dt)
    inp, out = InputParameter(j), OutputParameter(j)
    inp.max_velocity = vmax
    inp.max_acceleration = inf if acceleration_limits is None else acceleration_limits
    inp.max_jerk = inf if jerk_limits is None else jerk_limits
    inp.minimum_duration = dt
    v = np.gradient(q, dt, axis=0) if n > 1 else np.zeros_like(q)
    v = np.clip(v, -vmax, vmax)
    inp.current_position, inp.current_velocity, inp.current_acceleration = q[0], v[0], 0 * vmax
    res = np.empty_like(q)
    res[0] = q[0]
    brake = None
    if position_limits is not None and acceleration_limits is not None:
        lo, hi = np.asarray(position_limits, np.float64).T
        brake = _BRAKE_SHARE * np.asarray(acceleration_limits, np.float64)
    for k in range(1, n):
        target, target_v = q[k], v[k]
        if brake is not None:
            cur = np.asarray(inp.current_position)
            up = np.clip(np.sqrt(2 * brake * np.maximum(hi - cur, 0.0)), _MIN_SPEED, vmax)
            down = np.clip(np.sqrt(2 * brake * np.maximum(cur - lo, 0.0)), _MIN_SPEED, vmax)
            inp.max_velocity, inp.min_velocity = up, -down
            target = np.clip(target, lo, hi)
            reach_up = np.sqrt(2 * brake * np.maximum(hi - target, 0.0))
            reach_down = np.sqrt(2 * brake * np.maximum(target - lo, 0.0))
            target_v = np.clip(target_v, -np.minimum(down, reach_down), np.minimum(up, reach_up))
        inp.target_position = target
        inp.target_acceleration = 0 * vmax
        # a target state the bounds near a limit cannot reach exactly: arrive at rest instead,
        # or, failing that too, without the bounds (the row is clipped below)
        for attempt in range(3):
            inp.target_velocity = target_v if attempt == 0 else 0 * vmax
            if attempt == 2:
                inp.max_velocity, inp.min_velocity = vmax, -vmax
            try:
                status = otg.update(inp, out)
            except (RuckigError, ValueError):  # ValueError: an error code Result lacks
                continue
            if status in (Result.Working, Result.Finished):
                break
        else:
            raise RuntimeError(f"ruckig found no move at row {k} within the joint limits")
        res[k] = out.new_position
        out.pass_to_input(inp)
    if position_limits is not None:
        res = np.clip(res, *np.asarray(position_limits, np.float64).T)
    return res
