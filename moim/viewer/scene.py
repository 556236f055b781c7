"""What the browser replay draws, computed on the host with MuJoCo: the replay data.

The browser does no kinematics. The robot is its MJCF's visible geoms (groups 0-2, the ones
MuJoCo's own viewer shows; collision geoms sit in group 3), meshes as MuJoCo compiled them
(vertices in the geom frame [m], triangles), primitives by type and size. Each keyframe holds
the world pose of every moving body from ``mj_kinematics``: for the robot (the rollout's
``qpos``), the ghost (its ``ref_qpos``), and the person's arm (the reference's
``human_points``, thorax/shoulder/elbow/wrist [m]), all in the robot base frame (= world,
z up). Keyframes come at the display rate (:data:`DISPLAY_FPS`, every ``stride``-th row as the
MP4s pick them; at most :data:`MAX_KEYFRAMES` a track), not every control step; the page
interpolates between them.

Schema (:func:`replay_json`, ``format = "moim.replay"``, ``version = 1``)::

    robot:  name, bodies (B names), moving (B bools), static_pose (B x [x y z qw qx qy qz] for
            bodies welded to the world, else null), geoms ([{body, type, size, pos, quat,
            rgba, mesh}]: geom pose in its body frame, MuJoCo sizes [m]), meshes ([{vert, normal,
            face}] array ids: :func:`crease_normals`), ghost_rgba
    clips:  [{name, duration_s, video: {frames: [JPEG base64], width, height, path} | null,
             tracks: [{name, n, dt_s, poses, ghost, person, ee_error_m, source_time,
                       video_frame}]}]   (array ids or null)
    arrays: {id: {dtype: f4|u2|u4|i2, shape, b64, scale}}   (little-endian; identical arrays
            stored once; an i2 array is ``value = int * scale[i % len(scale)]``)

``poses``/``ghost``: (N, M, 7) i2 (:meth:`ArrayStore.add_poses`), the M moving bodies
[m, unit quaternion w x y z];
``person``: (N, 4, 3) f4 [m], NaN where the person was not seen; ``ee_error_m``: (N,) f4
|x_ee_ref - x_ee| [m]; ``source_time``: (N,) f4 [s] of the source motion; ``video_frame``:
(N,) u2 index into ``video.frames``.
"""

from __future__ import annotations

import base64
import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from moim.eval.report import EE  # the end-effector's index in Rollout.site_pos
from moim.motion.reference import ReferenceMotion
from moim.motion.rollout import Rollout, reference_times
from moim.robots import RobotSpec

FORMAT = "moim.replay"
VERSION = 1
DISPLAY_FPS = 30.0  # keyframes per second of motion, at most
MAX_KEYFRAMES = 9000  # per track (6 min at 25/s, ~3 MB in the page); longer clips get fewer
POSITION_STEP_M = 1e-4  # body positions are stored as int16 multiples of this [m]
CREASE_DEG = 30.0  # mesh edges sharper than this stay sharp (normals are not averaged over them)
VISIBLE_GROUPS = (0, 1, 2)  # MuJoCo's viewer shows geom groups 0-2 by default
GHOST_RGBA = (0.3, 0.6, 1.0, 0.35)  # when the robot has no scene_ghost geoms to take it from
_GEOM_TYPES = {2: "sphere", 3: "capsule", 4: "ellipsoid", 5: "cylinder", 6: "box", 7: "mesh"}


def keyframe_rows(
    num_rows: int, dt: float, max_fps: float = DISPLAY_FPS
) -> tuple[np.ndarray, float]:
    """Rows shown as keyframes and their spacing [s]: every ``stride``-th row,
    ``stride = ceil((1 / dt) / max_fps)`` (as the MP4s pick their frames), and a longer
    stride where that would exceed :data:`MAX_KEYFRAMES`."""
    stride = max(1, math.ceil((1.0 / dt) / max_fps - 1e-9), math.ceil(num_rows / MAX_KEYFRAMES))
    rows = np.arange(0, num_rows, stride)
    return rows, dt * stride


class ArrayStore:
    """Binary arrays of one replay, base64 in the JSON; identical arrays are stored once."""

    def __init__(self) -> None:
        self.arrays: dict[str, dict[str, Any]] = {}
        self._ids: dict[str, str] = {}

    def add(self, a: np.ndarray, dtype: str = "f4") -> str:
        """Store ``a`` as ``dtype`` (``f4``, ``u2``, ``u4``); its id."""
        a = np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<"))
        return self._put(a, {"dtype": dtype})

    def add_scaled(self, a: np.ndarray, scale: list[float]) -> str:
        """Store ``a`` (..., K) as 16-bit integer multiples of ``scale`` (K steps, one per last
        axis component); as f4 where a value does not fit."""
        a = np.asarray(a, np.float64)
        q = np.rint(a / np.asarray(scale))
        if np.abs(q).max(initial=0) > 32767:
            return self.add(a)
        return self._put(
            np.ascontiguousarray(q, dtype="<i2"),
            {"dtype": "i2", "scale": [float(x) for x in scale]},
        )

    def add_poses(self, poses: np.ndarray) -> str:
        """Store body poses (..., 7) [m, quaternion] as 16-bit integers: positions in steps of
        :data:`POSITION_STEP_M` (within +-3.27 m, else as f4), quaternion components in steps
        of 1/32767 -- half the bytes of f4, below a tenth of a millimetre on screen."""
        return self.add_scaled(poses, [POSITION_STEP_M] * 3 + [1 / 32767] * 4)

    def _put(self, a: np.ndarray, head: dict[str, Any]) -> str:
        raw = a.tobytes()
        digest = hashlib.sha1(raw + str((a.shape, head)).encode()).hexdigest()
        if digest not in self._ids:
            key = f"a{len(self._ids)}"
            self._ids[digest] = key
            self.arrays[key] = {
                **head,
                "shape": list(a.shape),
                "b64": base64.b64encode(raw).decode("ascii"),
            }
        return self._ids[digest]


class RobotPoser:
    """World poses of the drawn bodies of one robot for joint angles; ids resolved once."""

    def __init__(self, spec: RobotSpec):
        import mujoco

        self.spec = spec
        self.model = spec.load_model("robot")
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.geom_ids = [
            g
            for g in range(m.ngeom)
            if int(m.geom_group[g]) in VISIBLE_GROUPS and int(m.geom_type[g]) in _GEOM_TYPES
        ]
        self.body_ids = sorted({int(m.geom_bodyid[g]) for g in self.geom_ids})
        self.moving = [int(m.body_weldid[b]) != 0 for b in self.body_ids]
        self.moving_ids = [b for b, mv in zip(self.body_ids, self.moving, strict=True) if mv]
        self.qpos_adr = np.array([m.jnt_qposadr[m.joint(j).id] for j in spec.joints], dtype=int)
        self._kinematics = mujoco.mj_kinematics

    def poses(self, qpos: np.ndarray) -> np.ndarray:
        """(N, J) [rad] -> (N, M, 7) f4: position [m] and quaternion (w x y z) of each moving
        body, world frame. Joints past ``J`` (e.g. fingers) stay at 0."""
        qpos = np.atleast_2d(np.asarray(qpos, np.float64))
        if qpos.shape[1] > len(self.qpos_adr):
            raise ValueError(
                f"{qpos.shape[1]} joint angles for {self.spec.name}'s {len(self.qpos_adr)} joints"
            )
        adr = self.qpos_adr[: qpos.shape[1]]
        ids = self.moving_ids
        out = np.empty((qpos.shape[0], len(ids), 7), np.float32)
        d = self.data
        for t, q in enumerate(qpos):
            d.qpos[adr] = q
            self._kinematics(self.model, d)
            out[t, :, :3] = d.xpos[ids]
            out[t, :, 3:] = d.xquat[ids]
        return out

    def geometry(self, store: ArrayStore) -> dict[str, Any]:
        """The ``robot`` block of the replay (see the module docstring)."""
        m = self.model
        self.data.qpos[:] = 0
        self._kinematics(m, self.data)
        meshes: dict[int, int] = {}
        mesh_list: list[dict[str, str]] = []
        geoms = []
        for g in self.geom_ids:
            kind = _GEOM_TYPES[int(m.geom_type[g])]
            mesh = None
            if kind == "mesh":
                k = int(m.geom_dataid[g])
                if k not in meshes:
                    v0, nv = int(m.mesh_vertadr[k]), int(m.mesh_vertnum[k])
                    f0, nf = int(m.mesh_faceadr[k]), int(m.mesh_facenum[k])
                    vert, normal, face = crease_normals(
                        m.mesh_vert[v0 : v0 + nv], m.mesh_face[f0 : f0 + nf]
                    )
                    meshes[k] = len(mesh_list)
                    mesh_list.append(
                        {
                            "vert": store.add(vert, "f4"),
                            "normal": store.add_scaled(normal, [1 / 32767] * 3),
                            "face": store.add(face, "u2" if len(vert) < 65536 else "u4"),
                        }
                    )
                mesh = meshes[k]
            mat = int(m.geom_matid[g])
            rgba = m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[g]
            geoms.append(
                {
                    "body": self.body_ids.index(int(m.geom_bodyid[g])),
                    "type": kind,
                    "size": _floats(m.geom_size[g]),
                    "pos": _floats(m.geom_pos[g]),
                    "quat": _floats(m.geom_quat[g]),
                    "rgba": _floats(rgba),
                    "mesh": mesh,
                }
            )
        d = self.data
        return {
            "name": self.spec.name,
            "bodies": [m.body(b).name for b in self.body_ids],
            "moving": self.moving,
            "static_pose": [
                None if mv else _floats(np.concatenate([d.xpos[b], d.xquat[b]]))
                for b, mv in zip(self.body_ids, self.moving, strict=True)
            ],
            "geoms": geoms,
            "meshes": mesh_list,
            "ghost_rgba": list(ghost_rgba(self.spec)),
        }


def crease_normals(
    vert: np.ndarray, face: np.ndarray, crease_deg: float = CREASE_DEG
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A mesh with vertex normals that keep its sharp edges: ``(vert (V', 3), normal (V', 3),
    face (F, 3))``. Each corner's normal is the area-weighted mean of the normals of the faces
    around its vertex that lie within ``crease_deg`` of its own face's; corners of one vertex
    whose normals agree share it again, the others get copies (V' >= V). Like MuJoCo's own
    normals (``smoothnormal="false"``: faces at large angles are left out of a vertex's
    mean), so cube edges stay sharp; computed here, so the browser computes none."""
    vert = np.asarray(vert, np.float64)
    face = np.asarray(face, np.int64)
    cross = np.cross(vert[face[:, 1]] - vert[face[:, 0]], vert[face[:, 2]] - vert[face[:, 0]])
    unit = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-30)
    c_face = np.repeat(np.arange(len(face)), 3)  # corner -> its face
    c_vert = face.ravel()  # corner -> its vertex
    order = np.argsort(c_vert, kind="stable")
    size = np.bincount(c_vert, minlength=len(vert))  # corners per vertex
    start = np.concatenate([[0], np.cumsum(size)[:-1]])
    # every ordered pair (corner i, corner j) of one vertex: i's normal gathers j's face
    d = size[c_vert[order]]
    i = np.repeat(order, d)
    first = start[c_vert[i]]
    offset = np.arange(len(i)) - np.repeat(np.cumsum(d) - d, d)
    j = order[first + offset]
    near = np.einsum("ij,ij->i", unit[c_face[i]], unit[c_face[j]]) >= np.cos(np.radians(crease_deg))
    normal = np.zeros((len(c_vert), 3))
    np.add.at(normal, i[near], cross[c_face[j[near]]])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
    # corners of one vertex with the same normal (to 1e-3) share one output vertex
    key = np.concatenate([c_vert[:, None], np.rint(normal * 1000).astype(np.int64)], axis=1)
    _, first_corner, new = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return (
        vert[c_vert[first_corner]].astype(np.float32),
        normal[first_corner].astype(np.float32),
        new.reshape(-1, 3),
    )


def ghost_rgba(spec: RobotSpec) -> tuple[float, ...]:
    """The colour of the robot's ``scene_ghost`` copy (its first ghost geom), as the MP4s show it."""
    import mujoco

    try:
        m = spec.load_model("scene_ghost")
    except (ValueError, OSError):
        return GHOST_RGBA
    for g in range(m.ngeom):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if name.startswith(spec.ghost_prefix):
            mat = int(m.geom_matid[g])
            return tuple(_floats(m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[g]))
    return GHOST_RGBA


@dataclass
class SourceFrames:
    """Frames of the source video shown beside the replay: JPEGs and, per track keyframe,
    which of them (:func:`source_frames`)."""

    path: Path
    jpegs: list[str]  # base64
    width: int  # [px]
    height: int  # [px]
    frame_times: np.ndarray  # (K,) [s] in the video, of each JPEG
    index: dict[str, np.ndarray] = field(default_factory=dict)  # track -> (N,) into jpegs


def _floats(a) -> list[float]:
    return [round(float(x), 7) for x in np.ravel(a)]


def rollout_track(
    store: ArrayStore,
    poser: RobotPoser,
    name: str,
    rollout: Rollout,
    ref: ReferenceMotion | None,
    max_fps: float = DISPLAY_FPS,
) -> tuple[dict[str, Any], np.ndarray | None]:
    """One track of a clip for a rollout: ``(track, source times [s] of its keyframes or
    None)``. ``ref`` (the reference the rollout followed) gives the person and the source
    times; without it the person is not drawn."""
    rows, kdt = keyframe_rows(rollout.num_steps, rollout.dt, max_fps)
    ee = np.linalg.norm(rollout.site_pos[rows, EE] - rollout.ref_site_pos[rows, EE], axis=-1)
    person = src_t = None
    if ref is not None:
        t = reference_times(rollout, ref)[rows]
        person, src_t = _person_and_source_time(ref, t)
    track = {
        "name": name,
        "n": int(len(rows)),
        "dt_s": float(kdt),
        "poses": store.add_poses(poser.poses(rollout.qpos[rows])),
        "ghost": store.add_poses(poser.poses(rollout.ref_qpos[rows])),
        "person": None if person is None else store.add(person),
        "ee_error_m": store.add(ee),
        "source_time": None if src_t is None else store.add(src_t),
        "video_frame": None,
    }
    return track, src_t


def reference_track(
    store: ArrayStore,
    poser: RobotPoser,
    ref: ReferenceMotion,
    name: str = "reference",
    max_fps: float = DISPLAY_FPS,
) -> tuple[dict[str, Any], np.ndarray]:
    """One track showing a reference alone: the robot at its joint angles, the person beside
    it, no ghost; ``(track, source times [s] of its keyframes)``."""
    rows, kdt = keyframe_rows(ref.num_frames, ref.dt, max_fps)
    person, src_t = _person_and_source_time(ref, rows * ref.dt)
    track = {
        "name": name,
        "n": int(len(rows)),
        "dt_s": float(kdt),
        "poses": store.add_poses(poser.poses(ref.qpos[rows])),
        "ghost": None,
        "person": None if person is None else store.add(person),
        "ee_error_m": None,
        "source_time": store.add(src_t),
        "video_frame": None,
    }
    return track, src_t


def _person_and_source_time(
    ref: ReferenceMotion, t: np.ndarray
) -> tuple[np.ndarray | None, np.ndarray]:
    """The person's points (N, 4, 3) [m] (None where the reference has none, e.g. the study's
    qpos files) and the source time (N,) [s] at reference times ``t`` [s], linearly
    interpolated between rows (a NaN point stays NaN)."""
    pos = np.clip(np.asarray(t) / ref.dt, 0, ref.num_frames - 1)
    i0 = np.floor(pos).astype(int)
    i1 = np.minimum(i0 + 1, ref.num_frames - 1)
    w = (pos - i0)[:, None, None]
    hp = np.asarray(ref.human_points)
    person = ((1 - w) * hp[i0] + w * hp[i1]).astype(np.float32)
    st = np.asarray(ref.source_time)
    src_t = (1 - w[:, 0, 0]) * st[i0] + w[:, 0, 0] * st[i1]
    return (None if np.isnan(person).all() else person), src_t.astype(np.float32)


def clip_json(
    store: ArrayStore,
    name: str,
    tracks: list[dict[str, Any]],
    video: SourceFrames | None = None,
) -> dict[str, Any]:
    """A clip of the replay: its tracks (the same reference under different controllers)
    and the source video frames in step with them."""
    if video is not None:
        for tr in tracks:
            if tr["name"] in video.index:
                tr["video_frame"] = store.add(video.index[tr["name"]], "u2")
    return {
        "name": name,
        "duration_s": max(t["n"] * t["dt_s"] for t in tracks),
        "tracks": tracks,
        "video": None
        if video is None
        else {
            "path": str(video.path),
            "frames": video.jpegs,
            "width": video.width,
            "height": video.height,
        },
    }


def replay_json(
    robot: Mapping[str, Any], clips: list[dict[str, Any]], store: ArrayStore
) -> dict[str, Any]:
    """The whole replay (see the module docstring)."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "robot": dict(robot),
        "clips": clips,
        "arrays": store.arrays,
    }
