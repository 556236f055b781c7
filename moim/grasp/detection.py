"""Grasp detection: the object is grasped when BOTH fingers touch it AND it is off the table.

"Touch" = a contact between a finger's collision geom and the object with penetration
distance ``dist <= touch_tol`` [m] (MuJoCo's soft contacts sit at small negative ``dist``
while pressed). "Off the table" = no object-table contact within ``touch_tol`` AND the
object's centre at least ``lift_min`` [m] above its resting height (table + half height).

Two implementations of the same rule: :func:`grasp_state_c` for MuJoCo C ``MjData`` (host,
scripted tests) and :func:`grasp_state_mjx` as a pure JAX function of ``mjx.Data`` (jit /
vmap inside the env). Geom ids are resolved once in :class:`GraspIds`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from moim.grasp.assets import GripperAssets, gripper_assets

TOUCH_TOL = 0.0  # [m]
LIFT_MIN = 0.005  # [m]


@dataclass(frozen=True)
class GraspIds:
    """MuJoCo ids of what detection looks at."""

    left: np.ndarray  # geom ids of the left finger's collision geoms
    right: np.ndarray
    obj: int  # object geom
    table: int  # table geom
    obj_body: int

    @classmethod
    def from_model(cls, model: mujoco.MjModel, assets: GripperAssets | None = None) -> GraspIds:
        a = assets or gripper_assets()
        return cls(
            left=np.array([model.geom(g).id for g in a.left_pads]),
            right=np.array([model.geom(g).id for g in a.right_pads]),
            obj=model.geom(a.object_geom).id,
            table=model.geom(a.table_geom).id,
            obj_body=model.body(a.object_body).id,
        )


def _touching(g1, g2, dist, geoms, other, tol):
    """Any contact between one of ``geoms`` and ``other`` with dist <= tol (numpy or jax)."""
    hit_a = (g1[:, None] == geoms[None, :]).any(axis=1) & (g2 == other)
    hit_b = (g2[:, None] == geoms[None, :]).any(axis=1) & (g1 == other)
    return ((hit_a | hit_b) & (dist <= tol)).any()


def grasp_state_c(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    ids: GraspIds,
    rest_z: float,
    touch_tol: float = TOUCH_TOL,
    lift_min: float = LIFT_MIN,
) -> dict[str, bool]:
    """``left``, ``right`` (finger touches the object), ``on_table``, ``lifted`` and
    ``grasped`` for MuJoCo C data after ``mj_forward``/``mj_step``. ``rest_z`` [m]: object
    centre height when resting on the table."""
    n = data.ncon
    g1 = np.asarray(data.contact.geom1[:n])
    g2 = np.asarray(data.contact.geom2[:n])
    dist = np.asarray(data.contact.dist[:n])
    table = np.array([ids.table])
    left = bool(_touching(g1, g2, dist, ids.left, ids.obj, touch_tol))
    right = bool(_touching(g1, g2, dist, ids.right, ids.obj, touch_tol))
    on_table = bool(_touching(g1, g2, dist, table, ids.obj, touch_tol))
    lifted = (not on_table) and bool(data.xpos[ids.obj_body][2] >= rest_z + lift_min)
    return {
        "left": left,
        "right": right,
        "on_table": on_table,
        "lifted": lifted,
        "grasped": left and right and lifted,
    }


def grasp_state_mjx(
    data, ids: GraspIds, rest_z, touch_tol: float = TOUCH_TOL, lift_min: float = LIFT_MIN
) -> dict:
    """Pure-JAX twin of :func:`grasp_state_c` over ``mjx.Data`` contacts (fixed-size
    arrays; unused slots have geom -1 or positive dist). Returns boolean scalars."""
    import jax.numpy as jnp

    c = data._impl.contact
    g1, g2, dist = c.geom[:, 0], c.geom[:, 1], c.dist
    left = _touching(g1, g2, dist, jnp.asarray(ids.left), ids.obj, touch_tol)
    right = _touching(g1, g2, dist, jnp.asarray(ids.right), ids.obj, touch_tol)
    on_table = _touching(g1, g2, dist, jnp.asarray([ids.table]), ids.obj, touch_tol)
    lifted = ~on_table & (data.xpos[ids.obj_body, 2] >= rest_z + lift_min)
    return {
        "left": left,
        "right": right,
        "on_table": on_table,
        "lifted": lifted,
        "grasped": left & right & lifted,
    }
