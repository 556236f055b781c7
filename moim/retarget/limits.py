"""Kinematic limits for the IK that mink does not provide in the form needed here."""

from __future__ import annotations

import mink
import numpy as np
from mink.limits.limit import Constraint


class FrameVelocityLimit(mink.Limit):
    r"""Joint velocity limit across one control period, however many QP iterations it takes.

    mink's :class:`mink.VelocityLimit` bounds each QP step, :math:`|\Delta q| \le v_{max} dt`;
    iterating several times per frame could then move a joint by several times
    :math:`v_{max} dt`. This limit bounds the configuration reached in the frame instead:

    .. math:: q_{prev} - v_{max}\,dt \le q + \Delta q \le q_{prev} + v_{max}\,dt

    with :math:`q_{prev}` the previous frame's solution (set with :meth:`set_previous`) and
    ``dt`` the control period [s] given at construction (the ``dt`` passed to
    ``compute_qp_inequalities`` is the IK's integration step and is ignored). Inactive until
    a previous configuration is set.
    """

    def __init__(self, velocity_limits: np.ndarray, control_dt: float):
        self.max_step = np.asarray(velocity_limits, np.float64) * float(control_dt)  # (nv,) [rad]
        n = self.max_step.shape[0]
        self._g = np.vstack([np.eye(n), -np.eye(n)])
        self.q_prev: np.ndarray | None = None

    def set_previous(self, q_prev: np.ndarray | None) -> None:
        """Previous frame's joint angles (nv,) [rad], or ``None`` to switch the limit off."""
        self.q_prev = None if q_prev is None else np.array(q_prev, np.float64)

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> Constraint:
        del dt
        if self.q_prev is None:
            return Constraint()
        q = configuration.q
        upper = self.q_prev + self.max_step - q
        lower = q - (self.q_prev - self.max_step)
        # Never ask for more than "stay": keeps the QP feasible when q sits on the bound.
        return Constraint(
            G=self._g, h=np.concatenate([np.maximum(upper, 0.0), np.maximum(lower, 0.0)])
        )
