"""MP4 of one grasp episode: the gripper robot, the table and the episode's object.

The episode's states (full ``qpos``: arm, fingers, object free joint) are replayed through
``mj_forward`` in the mesh grasp scene rebuilt with that episode's object size, mass,
friction and table height (the table drawn as a 0.5 x 0.5 m top under the object; for
contacts it is a plane), and rendered offscreen as :mod:`moim.eval.render` does
(``MUJOCO_GL=egl``; :class:`moim.eval.render.RenderUnavailable` when no GL context) from a
camera looking at the point between the robot base and the object.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from moim.eval.render import VideoConfig, _label, _renderer, frame_plan, open_video_writer
from moim.grasp.assets import gripper_assets
from moim.grasp.scene import ObjectParams, build_scene
from moim.io import atomic_write


def object_params(shape: str, mjcf_size: np.ndarray, mass: float, friction: float) -> ObjectParams:
    """ObjectParams (full edges / diameter + height) from the env's MJCF size."""
    s = np.asarray(mjcf_size, float)
    size = tuple(2 * s) if shape == "box" else (2 * s[0], 2 * s[1])
    return ObjectParams(shape=shape, size=size, mass=float(mass), friction=float(friction))


def render_episode(
    qpos: np.ndarray,
    dt: float,
    params: ObjectParams,
    table_z: float,
    path: str | Path,
    cfg: VideoConfig | None = None,
    caption: str = "",
) -> dict[str, Any]:
    """Write the MP4 of ``qpos`` (T, nq) at control period ``dt`` [s] atomically."""
    import cv2
    import mujoco

    cfg = cfg or VideoConfig()
    model = build_scene(params, table_height=float(table_z))
    a = gripper_assets()
    table = model.geom(a.table_geom).id
    obj_adr = model.jnt_qposadr[model.joint(a.object_joint).id]
    model.geom_pos[table, :2] = qpos[0, obj_adr : obj_adr + 2]
    model.geom_size[table, :2] = 0.25
    cam = mujoco.MjvCamera()
    cam.lookat[:] = 0.5 * qpos[0, obj_adr : obj_adr + 3] + np.array([0.0, 0.0, 0.25])
    cam.distance = 1.8
    cam.azimuth = 225.0
    cam.elevation = -25.0
    if not cfg.high_quality:
        model.vis.quality.shadowsize = 0
        model.vis.quality.offsamples = 0
    data = mujoco.MjData(model)  # pyright: ignore[reportAttributeAccessIssue]
    if qpos.shape[1] != model.nq:
        raise ValueError(f"qpos has {qpos.shape[1]} columns, the grasp scene {model.nq}")
    rows, fps = frame_plan(len(qpos), dt, cfg.max_fps, cfg.max_seconds)
    renderer = _renderer(model, cfg)
    stats: dict[str, Any] = {}

    def _write(tmp: Path) -> None:
        writer = None
        t0 = time.perf_counter()
        try:
            for t in rows:
                data.qpos[:] = qpos[t]
                mujoco.mj_forward(model, data)  # pyright: ignore[reportAttributeAccessIssue]
                renderer.update_scene(data, camera=cam)
                frame = cv2.cvtColor(renderer.render(), cv2.COLOR_RGB2BGR)
                _label(frame, f"t = {t * dt:5.2f} s   {caption}")
                if writer is None:
                    writer = open_video_writer(tmp, fps, frame)
                writer.write(frame)
        finally:
            if writer is not None:
                writer.release()
        stats["total_fps"] = len(rows) / (time.perf_counter() - t0)

    try:
        atomic_write(path, _write)
    finally:
        renderer.close()
    return {"path": str(path), "frames": int(len(rows)), "fps": fps, **stats}
