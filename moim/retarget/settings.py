"""Retargeting settings: one ``ConfigDict`` per mode, overridable by dotted keys.

``default_config("faithful")`` reproduces the study (FACTS.md steps 3-6);
``default_config("improved")`` is moim's whole-arm retargeting. Override with
:func:`moim.config.apply_overrides`, e.g. ``{"smoothing.cutoff_hz": 4.0}`` or, on the
command line, ``--set timing.dt=0.01``. The full config used is stored in every reference
file (key ``settings``). :func:`make_config` builds and :func:`validate` checks a config
(ranges of every value, the QP solver, the robot: :func:`supported_robots`) before any work.
"""

from __future__ import annotations

import functools

from ml_collections import ConfigDict

from moim.errors import UnknownNameError

MODES = ("faithful", "improved")

STUDY_CONTROL_DT = 20.0 / 240.0  # [s] 20 PyBullet steps of 1/240 s per reference row


def _common() -> ConfigDict:
    c = ConfigDict()
    c.robot = "iiwa14"
    # Missing points (NaN) in the human motion: gaps up to this long are filled by cubic
    # interpolation in time (per coordinate); longer gaps are an input error.
    c.gaps = ConfigDict({"max_gap_s": 0.5})
    c.quality = ConfigDict(
        {
            # A frame's IK "converged" when the driven point is this close to its target [m].
            "converged_tol_m": 0.01,
            # Elbow flip: in one row, joint 4 changes sign with |dq4| above this, or joint 1
            # or 3 moves by more than pi/2 (the mirror elbow branch reached by a jump) [rad].
            "flip_jump_rad": 0.5,
            # Frame-to-frame jump counted when |q[t+1] - q[t]| (6 joints) exceeds this [rad].
            "jump_rad": 0.5,
        }
    )
    return c


def faithful_config() -> ConfigDict:
    """The study's method, step by step (FACTS.md 3-6); limits enforced (the study did not)."""
    c = _common()
    c.mode = "faithful"
    # Link rescaling: "study" = 0.34 / 0.40 / 0.40 m (robot.json "study"), "model" = the
    # converted iiwa's own 0.36 / 0.42 / 0.40 m (robot.json link_lengths_m).
    # sequential: the study's in-place rescaling (see moim.retarget.rescale); needed to
    # reproduce its retargeted sample.
    c.rescale = ConfigDict({"lengths": "study", "sequential": True})
    c.densify = ConfigDict(
        {
            "upsample_frames": 2048,  # wrist path cubic-spline upsampled to this many frames
            "jump_threshold_rad": 0.5,  # |q[t+1]-q[t]| (norm over 6 joints) that is a gap
            "jump_points": 150,  # cubic-spline points inserted into each gap
        }
    )
    c.ik = ConfigDict(
        {
            # The study's PyBullet IK drives link index 6 = lbr_iiwa_link_7's frame origin
            # (checked: pybullet.calculateInverseKinematics converges that point, not the
            # centre of mass); in our MJCF that is the origin of body "link7", 0.081 m past
            # the "wrist" site (joint 6 centre).
            "target_frame": "link7",
            "target_frame_type": "body",
            "damping": 0.1,  # the study's jointDamping, used as Levenberg-Marquardt damping
            "max_iters": 8,  # QP iterations per frame at most
            "tol_m": 1e-4,  # stop iterating when the target is this close [m]
            "solver": "daqp",
            "first_frame_iters": 200,  # iterations for frame 0 (from the zero pose)
            # "previous": warm start from the previous frame; "zero": every frame from the
            # zero pose with a rest-pose task toward the previous frame (the study's calls).
            "start": "previous",
            "rest_cost": 0.0,  # cost of that rest-pose (PostureTask) term; 0 = off
        }
    )
    c.smoothing = ConfigDict({"lowess_frac": 0.05})
    c.timing = ConfigDict({"dt": STUDY_CONTROL_DT, "keep_joints": 6})
    return c


def improved_config() -> ConfigDict:
    """Whole-arm retargeting: body-frame mapping, elbow + wrist IK, physical timing."""
    c = _common()
    c.mode = "improved"
    c.rescale = ConfigDict({"lengths": "model"})
    # The robot base's orientation in the person's body frame (moim.retarget.body_frame):
    # intrinsic x-y-z Euler angles [deg]. [0, 0, 0]: joint 1's axis along the person's
    # thorax -> shoulder direction and the robot's x axis forward, so a hanging arm is
    # horizontal for the robot and an arm raised sideways its straight-up (singular) pose.
    c.mounting = ConfigDict({"rotation_deg": [0.0, 0.0, 0.0]})
    # Zero-phase Butterworth low-pass on the human points before anything else
    # (cutoff_hz <= 0 or >= Nyquist: off).
    c.smoothing = ConfigDict({"cutoff_hz": 6.0, "order": 4})
    c.timing = ConfigDict(
        {
            "dt": 0.02,  # control period of the output rows [s]
            # How fast the robot plays the person's motion (:func:`parse_pace`):
            # "fastest": each stretch as fast as the joints' speed and acceleration limits
            #   allow along the IK's path, never faster than the person (``rule``);
            # "realtime": the person's clock, the joints follow as closely as their limits
            #   let them (the errors are what the limits leave);
            # "x2.5": a fixed slow-down factor (>= 1), likewise limited.
            "pace": "fastest",
            # The "fastest" pace's rule: "optimal" = time-optimal retiming of the IK's path
            # (toppra, moim.retarget.retime); "uniform" = the whole clip at the one slow-down its
            # fastest rows ask of an unconstrained IK pass (speed_percentile, max_time_scale);
            # "local" = that slow-down per stretch, eased over local_window_s.
            "rule": "optimal",
            # "optimal": the most any stretch slows down. The IK's path may ask no joint for
            # more than this times its speed limit (per second of the person's motion); near
            # a singularity, where following the person needs more, the arm falls behind for
            # a while (a bounded wrist error, reported) instead of the clip slowing down.
            "max_local_slowdown": 16.0,
            # "optimal": the time-optimal timing keeps the IK's path exactly; playing faster
            # (the limits times 1.25, 1.5, 2) leaves the arm a little behind the path where
            # the limits bind. The fastest of those whose lag (wrist distance from the path,
            # the limits kept) stays within this mean [m] and 2.5 x it at the 95th
            # percentile is taken. 0: the path exactly.
            "lag_budget_m": 0.01,
            # Keep the robot's acceleration (and jerk) limits too, where its robot.json has
            # them; false: speed limits only (the IK's path kept row for row where it is
            # within them, e.g. to study the IK on its own).
            "limit_acceleration": True,
            # Joint speed and acceleration limits are divided by this while timing (a margin
            # for the interpolation between rows); the final rows keep the limits themselves.
            "speed_margin": 1.05,
            # "uniform": percentile of the per-joint speeds used (100 = peak; lower leaves the
            # fastest rows to the IK's velocity limit, i.e. to lag).
            "speed_percentile": 100.0,
            "max_time_scale": 50.0,  # "uniform", "local": the largest slow-down
            "local_window_s": 0.25,  # "local": easing window [s of source time]
        }
    )
    c.ik = ConfigDict(
        {
            "solver": "daqp",
            "wrist_cost": 1.0,  # position FrameTask on the wrist site (joint 6 centre)
            "elbow_cost": 0.3,  # position FrameTask on the elbow site (joint 4 centre)
            # Posture toward 0 in the null space of the elbow + wrist tasks (joints 5-7 always,
            # joints 1 and 3 near the shoulder singularity / a straight elbow).
            "posture_cost": 0.1,
            # Singular values [m/rad] well below this count as free (null-space) directions.
            "posture_singular_damping": 0.02,
            "damping": 1e-3,  # LM damping: regularises each step toward the previous pose
            # mink's error-scaled LM term on the position tasks: steadies unreachable targets.
            "task_lm_damping": 1.0,
            "max_iters": 20,
            "tol_m": 5e-4,  # stop when wrist and elbow are this close [m] ...
            "step_tol_rad": 1e-4,  # ... or the step is this small [rad]
            "velocity_limits": True,  # |q[t] - q[t-1]| <= v_max * dt enforced in the QP
            "first_frame_iters": 300,
            "first_frame_cost_tol": 1e-5,  # [cost m^2]: solutions this close count as ties
            # Arms whose elbow bends one way only (joint 4's range on one side of 0, e.g. the
            # Panda) cannot pass through the straight arm onto the mirrored elbow branch: when
            # the tracked pose misses the wrist by more than this [m], the IK restarts from
            # the mirrored branches and moves there at the joint speed limits (0: never).
            "branch_restart_tol_m": 0.02,
            # Reachability check for frames the tracking IK misses by more than
            # quality.converged_tol_m: wrist-only multi-start IK, position limits only.
            "reach_seeds": 6,
            "reach_iters": 80,
        }
    )
    # Also run the IK on the unsmoothed points to measure the amplitude the filter keeps.
    c.quality.compare_unsmoothed = True
    return c


def default_config(mode: str = "improved") -> ConfigDict:
    """Default settings for ``mode`` (``faithful`` or ``improved``)."""
    if mode == "faithful":
        return faithful_config()
    if mode == "improved":
        return improved_config()
    raise UnknownNameError("retargeting mode", mode, list(MODES))


# --- validation ------------------------------------------------------------------------------
# Every check runs before any work (``moim retarget`` calls :func:`make_config` before it
# loads the motion); each error names the setting (dotted key) and the allowed range.

IK_START = ("previous", "zero")
TIMING_RULES = ("optimal", "uniform", "local")
PACES = ("fastest", "realtime", "xF (a slow-down factor F >= 1, e.g. x2.5)")


def parse_pace(text: object) -> float | None:
    """``timing.pace`` -> None for "fastest", else the fixed slow-down factor: 1 for
    "realtime", F for "xF" (F >= 1, finite). Anything else is a ``ValueError`` naming the
    valid values."""
    import math

    if text == "fastest":
        return None
    if text == "realtime":
        return 1.0
    if isinstance(text, str) and text[:1] in ("x", "X"):
        try:
            factor = float(text[1:])
        except ValueError:
            factor = math.nan
        if math.isfinite(factor) and factor >= 1.0:
            return factor
        raise ValueError(f"{text!r}: the factor after 'x' must be a number >= 1 (x1 = realtime)")
    raise ValueError(f"{text!r} is not a pace; valid: {', '.join(PACES)}")


FRAME_TYPES = ("body", "site")
ARM_JOINTS = 7  # the retargeting IK seeds and site roles are those of a 7-joint arm


def make_config(mode: str = "improved", robot: str = "iiwa14", overrides=None) -> ConfigDict:
    """``default_config(mode)`` for ``robot`` with dotted ``overrides`` applied, validated."""
    from moim.config import apply_overrides
    from moim.errors import ConfigError

    cfg = apply_overrides(default_config(mode), {"robot": robot})
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    for key, want in (("mode", mode), ("robot", robot)):
        if cfg[key] != want:
            raise ConfigError(f"set {key!r} with the {key} argument (--{key}), not as an override")
    validate(cfg)
    return cfg


def supported_robots() -> list[str]:
    """Registry robots retargeting can drive: a 7-joint arm whose ``robot`` MJCF has no other
    degrees of freedom (the IK, the reference format and the imitation env work on exactly
    the arm's joints)."""
    from moim.robots import available_robots

    return [n for n in available_robots() if _arm_only_dofs(n) is None]


@functools.lru_cache(maxsize=8)
def _robot_model(name: str):
    """The robot's ``robot`` MJCF compiled once per process, for the read-only checks here
    (the robot check and the IK target-frame check both need it)."""
    from moim.robots import get_robot

    return get_robot(name).load_model("robot")


def _arm_only_dofs(name: str) -> str | None:
    """Why robot ``name`` cannot be retargeted onto, or None when it can."""
    from moim.robots import get_robot

    spec = get_robot(name)
    if spec.num_joints != ARM_JOINTS:
        return f"it has {spec.num_joints} joints, retargeting drives {ARM_JOINTS}"
    nq = _robot_model(name).nq
    if nq != spec.num_joints:
        return (
            f"its MJCF has {nq} joint coordinates for its {spec.num_joints} arm joints "
            "(a gripper or other extra joints)"
        )
    return None


def check_robot(name: str) -> None:
    """Reject robots retargeting does not support, listing those it does."""
    from moim.errors import ConfigError
    from moim.robots import get_robot

    get_robot(name)  # unknown names -> the list of known robots
    why = _arm_only_dofs(name)
    if why is not None:
        hint = ""
        from moim.grasp.assets import COMPATIBLE_ROBOTS

        if name in COMPATIBLE_ROBOTS:
            hint = (
                f"; for grasping retarget onto {COMPATIBLE_ROBOTS[0]!r} (same arm): the grasp "
                f"env (moim train --config grasp) takes {COMPATIBLE_ROBOTS[0]!r} references"
            )
        raise ConfigError(
            f"robot {name!r} (--robot) cannot be retargeted onto: {why}; retargeting supports: "
            f"{', '.join(supported_robots()) or '(none)'}{hint}"
        )


def _get(cfg: ConfigDict, key: str):
    node = cfg
    for part in key.split("."):
        node = node[part]
    return node


def _is_number(v) -> bool:
    import math

    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _need(cfg: ConfigDict, key: str, ok, want: str) -> None:
    from moim.errors import ConfigError

    v = _get(cfg, key)
    if not ok(v):
        raise ConfigError(f"retarget setting {key} must be {want}, got {v!r}")


def _positive(cfg, *keys):
    for k in keys:
        _need(cfg, k, lambda v: _is_number(v) and v > 0, "a number > 0")


def _non_negative(cfg, *keys):
    for k in keys:
        _need(cfg, k, lambda v: _is_number(v) and v >= 0, "a number >= 0")


def _int_at_least(cfg, lo, *keys):
    for k in keys:
        _need(cfg, k, lambda v, lo=lo: _is_int(v) and v >= lo, f"an integer >= {lo}")


def _choice(cfg, key, allowed):
    _need(cfg, key, lambda v: v in allowed, f"one of {', '.join(map(str, allowed))}")


def validate(cfg: ConfigDict) -> None:
    """Reject settings that would crash or silently mis-retarget, naming the dotted key
    (checks the robot, the QP solver and the IK's target frame too)."""
    import qpsolvers

    from moim.errors import ConfigError
    from moim.retarget.rescale import LENGTH_SETS, chain_lengths
    from moim.robots import get_robot

    _choice(cfg, "mode", MODES)
    check_robot(cfg.robot)
    spec = get_robot(cfg.robot)
    _non_negative(cfg, "gaps.max_gap_s")
    _positive(cfg, "quality.converged_tol_m", "quality.flip_jump_rad", "quality.jump_rad")
    _choice(cfg, "rescale.lengths", LENGTH_SETS)
    chain_lengths(spec, cfg.rescale.lengths)  # "study" needs the robot's study lengths
    solvers = list(qpsolvers.available_solvers)
    _need(
        cfg,
        "ik.solver",
        lambda v: v in solvers,
        f"an installed QP solver ({', '.join(solvers) or 'none installed'})",
    )
    _int_at_least(cfg, 1, "ik.max_iters", "ik.first_frame_iters")
    _non_negative(cfg, "ik.tol_m", "ik.damping")
    _positive(cfg, "timing.dt")
    if cfg.mode == "faithful":
        _int_at_least(cfg, 1, "densify.upsample_frames")
        _int_at_least(cfg, 0, "densify.jump_points")
        _positive(cfg, "densify.jump_threshold_rad")
        _choice(cfg, "ik.target_frame_type", FRAME_TYPES)
        _choice(cfg, "ik.start", IK_START)
        _non_negative(cfg, "ik.rest_cost")
        _need(cfg, "smoothing.lowess_frac", lambda v: _is_number(v) and 0 < v <= 1, "in (0, 1]")
        _need(
            cfg,
            "timing.keep_joints",
            lambda v: _is_int(v) and 1 <= v <= spec.num_joints,
            f"an integer in 1..{spec.num_joints}",
        )
        model = _robot_model(spec.name)
        frame, kind = cfg.ik.target_frame, cfg.ik.target_frame_type
        try:
            model.body(frame) if kind == "body" else model.site(frame)
        except (KeyError, TypeError):
            raise ConfigError(
                f"retarget setting ik.target_frame: robot {spec.name!r} has no {kind} "
                f"named {frame!r}"
            ) from None
    else:
        _need(cfg, "smoothing.cutoff_hz", _is_number, "a number (<= 0: off)")
        _need(
            cfg,
            "mounting.rotation_deg",
            lambda v: isinstance(v, (list, tuple)) and len(v) == 3 and all(map(_is_number, v)),
            "three numbers [deg] (x-y-z Euler angles)",
        )
        _int_at_least(cfg, 1, "smoothing.order")
        try:
            parse_pace(cfg.timing.pace)
        except ValueError as e:
            raise ConfigError(f"retarget setting timing.pace: {e}") from None
        _choice(cfg, "timing.rule", TIMING_RULES)
        _choice(cfg, "timing.limit_acceleration", (True, False))
        _need(
            cfg,
            "timing.max_local_slowdown",
            lambda v: _is_number(v) and v >= 1,
            "a number >= 1 (a slow-down factor)",
        )
        _need(
            cfg,
            "timing.max_time_scale",
            lambda v: _is_number(v) and v >= 1,
            "a number >= 1 (a slow-down factor)",
        )
        _positive(cfg, "timing.speed_margin")
        _non_negative(cfg, "timing.local_window_s", "timing.lag_budget_m")
        _need(
            cfg,
            "timing.speed_percentile",
            lambda v: _is_number(v) and 0 <= v <= 100,
            "a percentile in [0, 100]",
        )
        _positive(cfg, "ik.wrist_cost", "ik.posture_singular_damping")
        _non_negative(
            cfg,
            "ik.elbow_cost",
            "ik.posture_cost",
            "ik.task_lm_damping",
            "ik.step_tol_rad",
            "ik.first_frame_cost_tol",
            "ik.branch_restart_tol_m",
        )
        _int_at_least(cfg, 0, "ik.reach_seeds")
        _int_at_least(cfg, 1, "ik.reach_iters")
