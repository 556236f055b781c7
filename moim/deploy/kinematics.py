"""Forward kinematics in NumPy from the kinematic chain an exported ``policy.json`` carries.

The chain is the MJCF's, written by ``moim export`` (:func:`moim.export.policy.kinematic_chain`):
bodies in tree order, each with its pose in its parent (``pos`` [m], ``quat`` w x y z) and at
most one hinge joint (``axis`` and ``pos`` in the body frame, ``index`` into the robot's joint
order); sites as (``body``, ``pos`` [m] in that body). Positions come out in the robot base
frame (the MJCF world, z up), the frame of every moim reference.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def _quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


class Chain:
    """FK of one tree of hinge joints; see the module docstring."""

    def __init__(self, chain: Mapping[str, Any]):
        bodies = list(chain["bodies"])
        self.body_names = tuple(str(b["name"]) for b in bodies)
        self.parent = [int(b["parent"]) for b in bodies]
        for i, p in enumerate(self.parent):
            if not -1 <= p < i:
                raise ValueError(f"kinematic chain: body {self.body_names[i]} has parent {p}")
        self.num_joints = int(chain["num_joints"])
        joints = [b.get("joint") or {} for b in bodies]
        # body angles = q @ select (J, B): the body's joint angle, 0 for a fixed body
        self._select = np.zeros((self.num_joints, len(bodies)))
        for i, j in enumerate(joints):
            if j:
                self._select[int(j["index"]), i] = 1.0
        rot0 = np.stack([_quat_to_matrix(b["quat"]) for b in bodies])
        self._pos0 = np.array([b["pos"] for b in bodies], np.float64)
        self._jpos = np.array([j.get("pos", (0.0, 0.0, 0.0)) for j in joints], np.float64)
        # body rotation in its parent, Rodrigues about the joint axis a (K = [a]x):
        # rot0 (I + sin q K + (1 - cos q) K^2) = A + sin q B + (1 - cos q) C
        k = np.zeros((len(bodies), 3, 3))
        for i, j in enumerate(joints):
            if j:
                a = np.asarray(j["axis"], np.float64) / np.linalg.norm(j["axis"])
                k[i] = [[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]
        self._a, self._b, self._c = rot0, rot0 @ k, rot0 @ k @ k
        self._anchored = bool(np.any(self._jpos))
        self._serial = self.parent == list(range(-1, len(bodies) - 1))
        self._template = np.zeros((1, len(bodies), 4, 4))  # local poses at q = 0
        self._template[..., 3, 3] = 1.0
        self._template[..., :3, 3] = self._pos0
        self.site_names = tuple(chain["sites"])
        self._site_body = np.array([int(chain["sites"][n]["body"]) for n in self.site_names])
        # homogeneous site points (S, 4, 1) in their bodies
        points = [[*chain["sites"][n]["pos"], 1.0] for n in self.site_names]
        self._site_point = np.array(points, np.float64)[..., None]
        self._picks: dict[tuple[str, ...] | None, tuple[np.ndarray, np.ndarray]] = {}

    def sites(self, q: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """Site positions [m], base frame: q (J,) [rad] -> (S, 3), or (T, J) -> (T, S, 3), for
        ``names`` (default: every site of the chain, in its order)."""
        q = np.asarray(q, np.float64)
        single = q.ndim == 1
        key = None if names is None else tuple(names)
        if key not in self._picks:  # (bodies, points) of these sites, once
            idx = (
                list(range(len(self.site_names)))
                if key is None
                else [self.site_names.index(n) for n in key]
            )
            self._picks[key] = (self._site_body[idx], self._site_point[idx])
        bodies, points = self._picks[key]
        out = (self._world(q[None] if single else q)[:, bodies] @ points)[..., :3, 0]
        return out[0] if single else out

    def _world(self, q: np.ndarray) -> np.ndarray:
        """(T, J) [rad] -> every body's pose in the base frame, (T, B, 4, 4) homogeneous."""
        t = q.shape[0]
        angles = q @ self._select  # (T, B)
        s, c = np.sin(angles)[..., None, None], 1.0 - np.cos(angles)[..., None, None]
        world = self._template.copy() if t == 1 else np.repeat(self._template, t, axis=0)
        world[..., :3, :3] = rot = self._a + s * self._b + c * self._c
        if self._anchored:  # a hinge turns about the axis through its anchor (body frame)
            world[..., :3, 3] += np.einsum("bij,bj->bi", self._a, self._jpos) - np.einsum(
                "tbij,bj->tbi", rot, self._jpos
            )
        if self._serial:  # prefix products in log2(B) batched steps (Hillis-Steele scan)
            d = 1
            while d < world.shape[1]:
                world[:, d:] = world[:, :-d] @ world[:, d:]
                d *= 2
        else:
            for i, p in enumerate(self.parent):
                if p >= 0:
                    world[:, i] = world[:, p] @ world[:, i]
        return world
