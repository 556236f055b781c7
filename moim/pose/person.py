"""One person, tracked consistently.

MediaPipe Pose (solutions API) follows a single person: on the first frame, and whenever
tracking is lost, its BlazePose detector picks the highest-scoring person; after that the
landmark model follows that person from its own previous region of interest. A switch can
only happen at a re-detection. We find such switches in the image landmarks and keep one
person:

1. Each detected frame gets a torso centre (mean of shoulders and hips, in pixels) and a
   torso size (shoulder-midpoint to hip-midpoint distance), both divided by the image
   diagonal.
2. Consecutive detections (gaps allowed) belong to the same *track* when the centre moves by
   at most ``max_jump`` and the size changes by at most a factor ``max_size_ratio``;
   otherwise a segment starts, and is joined to the earlier track whose last frame it
   matches by the same rule, else it becomes a new track.
3. The kept track is the one with the highest score = frames x mean size x mean centrality,
   centrality = 1 - (centre distance from the image centre) / (half diagonal): the most
   central, largest, longest-seen person. Frames of other tracks become gaps.
"""

from __future__ import annotations

import numpy as np

from moim.pose.mapping import MP

TORSO = (MP["l_shoulder"], MP["r_shoulder"], MP["l_hip"], MP["r_hip"])


def torso_geometry(image: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, 33, 2) normalised image landmarks -> centre (T, 2) and size (T,), / image diagonal."""
    px = np.asarray(image, np.float64) * np.array([width, height], dtype=np.float64)
    diag = float(np.hypot(width, height))
    centre = px[:, list(TORSO)].mean(axis=1) / diag
    shoulders = px[:, [MP["l_shoulder"], MP["r_shoulder"]]].mean(axis=1)
    hips = px[:, [MP["l_hip"], MP["r_hip"]]].mean(axis=1)
    size = np.linalg.norm(shoulders - hips, axis=-1) / diag
    return centre, size


def _same(c0, s0, c1, s1, max_jump: float, max_size_ratio: float) -> bool:
    ratio = max(s0, s1) / max(min(s0, s1), 1e-9)
    return bool(np.linalg.norm(c1 - c0) <= max_jump and ratio <= max_size_ratio)


def assign_tracks(
    centre: np.ndarray,
    size: np.ndarray,
    detected: np.ndarray,
    *,
    max_jump: float = 0.15,
    max_size_ratio: float = 1.6,
) -> np.ndarray:
    """Track label per frame (T,) int, -1 where nothing was detected (see module docstring)."""
    labels = np.full(len(detected), -1, dtype=int)
    last: list[int] = []  # last frame index of each track
    prev = -1
    for i in np.flatnonzero(detected).tolist():
        if prev >= 0 and _same(
            centre[prev], size[prev], centre[i], size[i], max_jump, max_size_ratio
        ):
            labels[i] = labels[prev]
        else:  # a new segment: rejoin the best-matching earlier track, else start one
            cands = [
                (np.linalg.norm(centre[i] - centre[f]), k)
                for k, f in enumerate(last)
                if _same(centre[f], size[f], centre[i], size[i], max_jump, max_size_ratio)
            ]
            if cands:
                labels[i] = min(cands)[1]
            else:
                labels[i] = len(last)
                last.append(i)
        last[labels[i]] = i
        prev = i
    return labels


def choose_person(
    image: np.ndarray,
    detected: np.ndarray,
    width: int,
    height: int,
    *,
    max_jump: float = 0.15,
    max_size_ratio: float = 1.6,
) -> tuple[np.ndarray, dict]:
    """Frames to keep (T,) bool (the chosen person's) and a report for the notes."""
    detected = np.asarray(detected, bool)
    if not detected.any():
        return detected.copy(), {"tracks": 0}
    centre, size = torso_geometry(image, width, height)
    labels = assign_tracks(centre, size, detected, max_jump=max_jump, max_size_ratio=max_size_ratio)
    mid = np.array([width, height]) / 2.0 / float(np.hypot(width, height))
    tracks = []
    for k in range(labels.max() + 1):
        f = labels == k
        centrality = 1.0 - np.linalg.norm(centre[f] - mid, axis=-1).mean() / 0.5
        tracks.append(
            {
                "track": k,
                "frames": int(f.sum()),
                "first_frame": int(np.flatnonzero(f)[0]),
                "mean_size": float(size[f].mean()),
                "centrality": float(centrality),
                "score": float(f.sum() * size[f].mean() * max(centrality, 0.0)),
            }
        )
    best = max(tracks, key=lambda r: r["score"])
    keep = labels == best["track"]
    report = {
        "rule": "MediaPipe detector's choice, then its tracking; re-detections that jump are "
        "split into tracks and the track with the highest frames x torso size x centrality "
        "is kept",
        "tracks": len(tracks),
        "kept_track": best["track"],
        "dropped_frames": int(detected.sum() - keep.sum()),
        "track_table": tracks[:10],
        "max_jump": max_jump,
        "max_size_ratio": max_size_ratio,
    }
    return keep, report
