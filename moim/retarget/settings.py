"""Retargeting settings: one ``ConfigDict`` per mode, overridable by dotted keys.

``default_config("faithful")`` reproduces the study (FACTS.md steps 3-6);
``default_config("improved")`` is moim's whole-arm retargeting. Override with
:func:`moim.config.apply_overrides`, e.g. ``{"smoothing.cutoff_hz": 4.0}`` or, on the
command line, ``--set timing.dt=0.01``. The full config used is stored in every reference
file (key ``settings``).
"""

from __future__ import annotations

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
    # Zero-phase Butterworth low-pass on the human points before anything else
    # (cutoff_hz <= 0 or >= Nyquist: off).
    c.smoothing = ConfigDict({"cutoff_hz": 6.0, "order": 4})
    c.timing = ConfigDict(
        {
            "dt": 0.02,  # control period of the output rows [s]
            # Slow-down factor >= 1 applied to the source's time (2 = half speed).
            "time_scale": 1.0,
            # If true, raise time_scale (never lower it) until the unconstrained IK's joint
            # speeds fit the robot's velocity limits (peak over the clip, times margin).
            "auto_time_scale": True,
            "speed_margin": 1.05,
            # Percentile of the per-joint speeds used (100 = peak; lower leaves the fastest
            # rows to the IK's velocity limit, i.e. to lag).
            "speed_percentile": 100.0,
            "max_time_scale": 50.0,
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
