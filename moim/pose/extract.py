"""Video -> :class:`moim.motion.HumanMotion`: the steps of ``moim extract``, composed.

1. ``video``: frames and fps from the container (clear errors for bad files);
2. ``mediapipe_pose``: 33 BlazePose world landmarks [m] per frame (+ hands, optional);
3. ``person``: keep one person (tracks split at jumps; the most central/largest kept);
4. ``filtering``: short gaps interpolated, long gaps reported, zero-phase low-pass;
5. ``mapping``: MediaPipe frame -> z-up world; H36M-17 and the arm chain;
6. ``hands``: open/closed per frame with a confidence.

:func:`landmarks_to_motion` (steps 4-6) is shared with the ``mediapipe`` loader
(:mod:`moim.sources.mediapipe_landmarks`), so landmark arrays made elsewhere go through the
same processing as a video.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from ml_collections import ConfigDict

from moim.errors import ConfigError, InputError
from moim.motion.human import ARMS, HumanMotion
from moim.pose import filtering, hands, mapping


def default_config() -> ConfigDict:
    """Every setting of extraction; override with ``--set key=value`` (dotted keys)."""
    return ConfigDict(
        {
            "pose": {
                "model_complexity": 1,
                "min_detection_confidence": 0.5,
                "min_tracking_confidence": 0.5,
                "smooth_landmarks": False,
            },  # MediaPipe's own filter; we filter below
            "video": {"max_side": 1280, "max_pixels": 50_000_000},
            "person": {"max_jump": 0.15, "max_size_ratio": 1.6},
            "gaps": {"max_gap_s": 0.25},  # gaps up to this long [s] are interpolated
            "filter": {"method": "butterworth", "cutoff_hz": 4.0, "order": 2},
            "hands": {
                "method": "pose",
                "r0": 0.30,
                "width": 0.04,
                "confidence_scale": 0.5,
                "match_radius": 0.08,
                "e0": 1.4,
                "e_width": 0.12,
            },
        }
    )


def _check_config(cfg: Any) -> None:
    if cfg.filter.method not in ("butterworth", "off"):
        raise ConfigError(
            f"filter.method must be 'butterworth' or 'off', got {cfg.filter.method!r}"
        )
    if cfg.hands.method not in ("pose", "mediapipe_hands", "off"):
        raise ConfigError(
            f"hands.method must be 'pose', 'mediapipe_hands' or 'off', got {cfg.hands.method!r}"
        )
    if cfg.gaps.max_gap_s < 0:
        raise ConfigError("gaps.max_gap_s must be >= 0")


def landmarks_to_motion(
    world_mp: np.ndarray,
    visibility: np.ndarray | None,
    *,
    fps: float,
    arm: str,
    source: str,
    source_format: str = "mediapipe",
    cfg: Any = None,  # a ConfigDict from default_config(); None = defaults
    hand: tuple[np.ndarray, np.ndarray] | None = None,
    notes: dict[str, Any] | None = None,
) -> HumanMotion:
    """(T, 33, 3) MediaPipe world landmarks [m] (y down; NaN rows = no detection) -> motion.

    ``visibility`` (T, 33) in [0, 1] (None = 1 where detected). ``hand`` = precomputed
    (hand_closed, hand_confidence) (T,), else computed by ``cfg.hands.method``.
    """
    cfg = default_config() if cfg is None else cfg
    _check_config(cfg)
    if arm not in ARMS:
        raise ConfigError(f"arm must be one of {ARMS}, got {arm!r}")
    world_mp = np.asarray(world_mp, np.float64)
    t = world_mp.shape[0]
    valid = np.asarray(np.isfinite(world_mp).all(axis=(1, 2)))
    if not valid.any():
        raise InputError(source, f"no person detected in any frame ({t} frames)")
    vis = np.ones(world_mp.shape[:2]) if visibility is None else np.asarray(visibility, float)
    vis = np.where(valid[:, None], np.clip(vis, 1e-3, 1.0), 0.0)

    max_gap = int(round(cfg.gaps.max_gap_s * fps))
    filled, gaps = filtering.fill_short_gaps(world_mp, valid, max_gap)
    vis_f, _ = filtering.fill_short_gaps(vis, valid, max_gap)
    now_valid = np.asarray(np.isfinite(filled).all(axis=(1, 2)))
    interp = now_valid & ~valid
    vis_f[interp] *= 0.5  # interpolated frames: half the neighbours' visibility
    vis_f[~now_valid] = 0.0
    if cfg.filter.method == "butterworth":
        smoothed, finfo = filtering.smooth(
            filled, now_valid, fps=fps, cutoff_hz=cfg.filter.cutoff_hz, order=cfg.filter.order
        )
    else:
        smoothed, finfo = filled, {"filter": "off"}

    world = mapping.mp_to_world(smoothed)
    h36m, conf17 = mapping.to_h36m17(world, vis_f)
    idx = list(mapping.ARM_INDICES[arm])
    hand_method = cfg.hands.method
    if hand is None:
        if cfg.hands.method == "mediapipe_hands":  # needs the video; landmarks only here
            hand_method = "pose"
        if cfg.hands.method == "off":
            hand = (np.full(t, np.nan), np.zeros(t))
        else:  # "pose"; a precomputed MediaPipe Hands channel is passed in as ``hand``
            hand = hands.hand_from_pose(
                smoothed,
                vis_f,
                arm,
                r0=cfg.hands.r0,
                width=cfg.hands.width,
                confidence_scale=cfg.hands.confidence_scale,
            )
    all_notes = {
        "frames": t,
        "detected_frames": int(valid.sum()),
        "detection_rate": float(valid.mean()),
        "gaps": {"max_interpolated_frames": max_gap, **gaps.to_dict()},
        "filter": finfo,
        "frame": "MediaPipe world landmarks rotated to z up: x toward the camera, y image "
        "right, z up; origin at the hip midpoint of each frame (no global translation)",
        "h36m_mapping": "pelvis = hip midpoint, thorax = shoulder midpoint, spine = their "
        "midpoint, neck = nose, head = ear midpoint",
        "confidence": "MediaPipe landmark visibility (min over the landmarks a joint is built "
        "from); interpolated frames get half; 0 = missing",
        "hands": hand_method,
        **(notes or {}),
    }
    return HumanMotion(
        points=h36m[:, idx],
        confidence=conf17[:, idx],
        other_shoulder=mapping.other_shoulder(h36m, arm),
        fps=float(fps),
        arm=arm,
        source=str(source),
        source_format=source_format,
        hand_closed=hand[0],
        hand_confidence=hand[1],
        h36m17=h36m,
        notes=all_notes,
    )


@dataclass
class Extraction:
    """Everything extraction produced: the motion plus what overlays and benchmarks need."""

    motion: HumanMotion
    image: np.ndarray  # (T, 33, 2) normalised image landmarks of the kept person (NaN = none)
    raw_world: np.ndarray  # (T, 33, 3) MediaPipe world landmarks before gaps/filtering
    visibility: np.ndarray  # (T, 33)
    info: Any  # moim.pose.video.VideoInfo
    seconds: float  # wall time of decoding + pose estimation [s]


def extract_video(
    path: str | Path,
    *,
    arm: str = "right",
    cfg: Any = None,  # a ConfigDict from default_config(); None = defaults
    fps: float | None = None,
    progress: bool = True,
) -> Extraction:
    """Run the whole extraction on a video file (see module docstring)."""
    import time

    import mediapipe as mp
    from tqdm import tqdm

    from moim.pose.mediapipe_pose import PoseEstimator
    from moim.pose.person import choose_person
    from moim.pose.video import iter_frames, probe_video

    cfg = default_config() if cfg is None else cfg
    _check_config(cfg)
    if arm not in ARMS:
        raise ConfigError(f"arm must be one of {ARMS}, got {arm!r}")
    path = Path(path)
    info = probe_video(path, max_side=cfg.video.max_side, max_pixels=cfg.video.max_pixels, fps=fps)
    side = "r_" if arm == "right" else "l_"
    world, vis, img, hc, hconf = [], [], [], [], []
    use_hands = cfg.hands.method == "mediapipe_hands"
    hand_est = (
        hands.HandsEstimator(
            match_radius=cfg.hands.match_radius, e0=cfg.hands.e0, width=cfg.hands.e_width
        )
        if use_hands
        else None
    )
    start = time.perf_counter()
    try:
        with PoseEstimator(
            model_complexity=cfg.pose.model_complexity,
            min_detection_confidence=cfg.pose.min_detection_confidence,
            min_tracking_confidence=cfg.pose.min_tracking_confidence,
            smooth_landmarks=cfg.pose.smooth_landmarks,
        ) as est:
            bar = tqdm(
                iter_frames(info),
                total=info.frame_count or None,
                unit="frame",
                desc=f"pose {path.name}",
                disable=not progress,
                leave=False,
            )
            for rgb in bar:
                out = est.process(rgb)
                if out is None:
                    out = (np.full((33, 3), np.nan), np.zeros(33), np.full((33, 2), np.nan))
                world.append(out[0])
                vis.append(out[1])
                img.append(out[2])
                if hand_est is not None:
                    c, k = hand_est.process(rgb, out[2][mapping.MP[side + "wrist"]])
                    hc.append(c)
                    hconf.append(k)
    finally:
        if hand_est is not None:
            hand_est.close()
    seconds = time.perf_counter() - start
    t = len(world)
    if t < 2:
        raise InputError(path, f"has {t} decodable frame(s); need at least 2")
    world_a = np.array(world)
    vis_a, img_a = np.array(vis), np.array(img)
    detected = np.asarray(np.isfinite(world_a).all(axis=(1, 2)))
    if not detected.any():
        raise InputError(path, f"no person detected in any frame ({t} frames read)")
    keep, person_report = choose_person(
        img_a,
        detected,
        *info.size,
        max_jump=cfg.person.max_jump,
        max_size_ratio=cfg.person.max_size_ratio,
    )
    world_a[~keep], img_a[~keep], vis_a[~keep] = np.nan, np.nan, 0.0
    hand = None
    if use_hands:
        hca, hka = np.array(hc), np.array(hconf)
        hca[~keep], hka[~keep] = np.nan, 0.0
        hand = (hca, hka)
    notes = {
        "video": {
            "width": info.width,
            "height": info.height,
            "scale": info.scale,
            "container_frames": info.frame_count,
            "fps": info.fps,
        },
        "model": f"MediaPipe Pose {mp.__version__} solutions API, "
        f"model_complexity={cfg.pose.model_complexity}, smooth_landmarks="
        f"{cfg.pose.smooth_landmarks}",
        "person": person_report,
        "pose_seconds": round(seconds, 3),
    }
    motion = landmarks_to_motion(
        world_a, vis_a, fps=info.fps, arm=arm, source=str(path), cfg=cfg, hand=hand, notes=notes
    )
    # Person-selection frames count as undetected for the rate the user sees.
    motion.notes["raw_detection_rate"] = float(detected.mean())
    return Extraction(motion, img_a, world_a, vis_a, info, seconds)
