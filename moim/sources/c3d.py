"""C3D marker files (lab motion capture) -> HumanMotion, joint centres from named markers.

Read with the ``c3d`` package. Lengths are converted with ``POINT:UNITS`` (mm, cm or m);
C3D labs record z up, so axes are kept as they are (lab frame). Joint centres (no offsets
applied; each point is the mean of its markers, all of which must be present):

=========  ==============================================  ===========================
point      markers, first set found wins                   anatomy
=========  ==============================================  ===========================
thorax     STER + T1, CLAV + C7, IJ + C7, STRN + C7        sternal notch / C7-T1 midpoint
shoulder   ACRO_tip, ACRO, ACROMION, SHO, SHOULDER          acromion (no drop applied)
elbow      EPICl + EPICm, ELBl + ELBm, LEL + MEL, ELB      epicondyles' midpoint
wrist      STYLr + STYLu, WRA + WRB, RSP + USP, WRIST      styloids' midpoint
=========  ==============================================  ===========================

Labels are compared case-insensitively without a ``Subject:`` prefix or ``_``; a side is
read from an ``R``/``L``/``Right``/``Left`` prefix or a ``_R``/``_L`` suffix (``RSHO``,
``LELB``). Markers without a side (the pyomeca file's ``ACRO_tip``, ``EPICl``...) belong to
the side they lie on, found from the trunk: forward = thorax front marker - back marker,
left = z x forward (per frame). Asking for an arm that has no markers is an :class:`InputError` that lists
the labels in the file.

Gaps: a marker whose residual is negative (the C3D "invalid" flag) or whose coordinates are
not finite is missing; a point missing any of its markers is NaN with confidence 0. Gaps are
reported in ``notes["gaps"]`` per point and per marker (frames, runs, longest run).
``other_shoulder``: the opposite side's shoulder marker if labelled, else the shoulder
mirrored across the sagittal plane through the thorax point (``notes`` says which).
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path
from typing import Any

import c3d
import numpy as np

from moim.errors import InputError
from moim.motion.human import HumanMotion
from moim.sources._mocap import check_arm_lengths, gap_report, segment_lengths, snap_fps

UNITS_M = {"mm": 0.001, "cm": 0.01, "m": 1.0}

# Marker sets per chain point, in order of preference (normalised: lower case, no "_").
THORAX_SETS: tuple[tuple[str, ...], ...] = (
    ("ster", "t1"), ("clav", "c7"), ("ij", "c7"), ("strn", "c7"),
)  # fmt: skip
ARM_SETS: dict[str, tuple[tuple[str, ...], ...]] = {
    "shoulder": (("acrotip",), ("acro",), ("acromion",), ("sho",), ("shoulder",)),
    "elbow": (("epicl", "epicm"), ("elbl", "elbm"), ("lel", "mel"), ("elb",)),
    "wrist": (("stylr", "stylu"), ("wra", "wrb"), ("rsp", "usp"), ("wrist",)),
}
ARM_BASES = {b for sets in ARM_SETS.values() for s in sets for b in s}


def read_c3d(path: Path) -> tuple[list[str], np.ndarray, float, str]:
    """Read labels, (T, N, 3) marker positions [m] (NaN = missing), rate [Hz], unit string."""
    if not path.exists():
        raise InputError(path, "file does not exist")
    if path.stat().st_size == 0:
        raise InputError(path, "file is empty")
    raw = path.read_bytes()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            reader = c3d.Reader(io.BytesIO(raw))
            frames = [p for _, p, _ in reader.read_frames()]
            expected = reader.last_frame - reader.first_frame + 1
            labels = [str(s).strip() for s in reader.point_labels]
            rate = float(reader.point_rate)
            units_param = reader.get("POINT:UNITS")
            units = units_param.string_value.strip().lower() if units_param is not None else "mm"
    except Exception as e:  # the c3d package raises AssertionError, struct.error, ...
        raise InputError(path, f"not a readable C3D file ({type(e).__name__}: {e})") from None
    if len(frames) != expected:
        why = f" ({caught[0].message})" if caught else ""
        raise InputError(
            path, f"truncated: the header says {expected} frames, could read {len(frames)}{why}"
        )
    if len(frames) < 2 or not labels:
        raise InputError(
            path, f"has {len(frames)} frames and {len(labels)} markers; need 2 and some"
        )
    if units not in UNITS_M:
        raise InputError(path, f"POINT:UNITS is {units!r}; expected one of {sorted(UNITS_M)}")
    data = np.stack(frames).astype(np.float64)  # (T, N, 5): x, y, z, residual, cameras
    xyz = data[..., :3] * UNITS_M[units]
    missing = (data[..., 3] < 0) | ~np.isfinite(xyz).all(-1)
    xyz[missing] = np.nan
    return labels, xyz, rate, units


def _split_label(label: str) -> tuple[str | None, str]:
    """(side or None, normalised base) of a marker label: ``"Sub:RSHO"`` -> ("right", "sho")."""
    name = label.split(":")[-1].strip().lower()
    flat = name.replace("_", "")
    if flat in ARM_BASES or any(flat in s for s in THORAX_SETS):
        return None, flat
    for prefix, side in (("right", "right"), ("left", "left"), ("r", "right"), ("l", "left")):
        if flat.startswith(prefix) and flat[len(prefix) :] in ARM_BASES:
            return side, flat[len(prefix) :]
    for suffix, side in (("_right", "right"), ("_left", "left"), ("_r", "right"), ("_l", "left")):
        if name.endswith(suffix):
            return side, name[: -len(suffix)].replace("_", "")
    return None, flat


def _index(labels: list[str]) -> dict[tuple[str | None, str], int]:
    out: dict[tuple[str | None, str], int] = {}
    for i, lab in enumerate(labels):
        out.setdefault(_split_label(lab), i)
    return out


def _find_set(
    index: dict[tuple[str | None, str], int], sets: tuple[tuple[str, ...], ...], side: str | None
) -> list[int] | None:
    for names in sets:
        if all((side, n) in index for n in names):
            return [index[(side, n)] for n in names]
    return None


def _mean_point(xyz: np.ndarray, idx: list[int]) -> np.ndarray:
    """(T, 3) mean of markers ``idx``; NaN in a frame where any of them is missing."""
    return xyz[:, idx].mean(axis=1)


def _left_axes(xyz: np.ndarray, thorax_idx: list[int]) -> np.ndarray | None:
    """(T, 3) body-left unit vectors z x (front - back trunk marker); NaN where missing."""
    if len(thorax_idx) != 2:
        return None
    fwd = xyz[:, thorax_idx[0]] - xyz[:, thorax_idx[1]]
    left = np.cross(np.array([0.0, 0.0, 1.0]), fwd)
    norm = np.linalg.norm(left, axis=-1, keepdims=True)
    return np.where(norm > 1e-6, left / np.maximum(norm, 1e-12), np.nan)


def load_c3d(path: Path, arm: str) -> HumanMotion:
    """Load one arm's joint centres from a C3D marker file as a :class:`HumanMotion` [m], z up."""
    path = Path(path)
    labels, xyz, rate, units = read_c3d(path)
    index = _index(labels)
    listing = ", ".join(lab.split(":")[-1] for lab in labels)
    thorax_idx = _find_set(index, THORAX_SETS, None)
    if thorax_idx is None:
        want = " or ".join("+".join(s).upper() for s in THORAX_SETS)
        raise InputError(path, f"no trunk markers for the thorax ({want}); markers: {listing}")
    thorax = _mean_point(xyz, thorax_idx)
    left = _left_axes(xyz, thorax_idx)
    other_arm = "left" if arm == "right" else "right"

    chain = {p: _find_set(index, sets, arm) for p, sets in ARM_SETS.items()}
    unsided = {p: _find_set(index, sets, None) for p, sets in ARM_SETS.items()}
    side_of_unsided = None
    if unsided["shoulder"] is not None and left is not None:
        lateral = ((_mean_point(xyz, unsided["shoulder"]) - thorax) * left).sum(-1)
        if np.isfinite(lateral).any():
            side_of_unsided = "left" if np.nanmedian(lateral) > 0 else "right"
    if side_of_unsided in (arm, None):
        chain = {p: chain[p] or unsided[p] for p in chain}
    missing = [p for p, idx in chain.items() if idx is None]
    if missing:
        extra = (
            f" (the unsided arm markers lie on the {side_of_unsided} side)"
            if side_of_unsided
            else ""
        )
        raise InputError(
            path,
            f"no {arm}-arm markers for the {', '.join(missing)}{extra}; markers: {listing}",
        )
    idx_sets: dict[str, list[int]] = {"thorax": thorax_idx, **chain}  # type: ignore[dict-item]
    points = np.stack(
        [_mean_point(xyz, idx_sets[p]) for p in ("thorax", "shoulder", "elbow", "wrist")], axis=1
    )
    check_arm_lengths(path, points, hint=f" (POINT:UNITS = {units!r})")
    confidence = np.where(np.isfinite(points).all(axis=-1), 1.0, 0.0)

    other_idx = _find_set(index, ARM_SETS["shoulder"], other_arm)
    if other_idx is not None:
        other_shoulder, other_note = _mean_point(xyz, other_idx), labels[other_idx[0]]
    elif left is not None:
        d = ((points[:, 1] - thorax) * left).sum(-1, keepdims=True)
        other_shoulder = points[:, 1] - 2.0 * d * left
        other_note = "shoulder mirrored across the sagittal plane through the thorax point"
    else:
        other_shoulder, other_note = np.full_like(thorax, np.nan), "unknown"

    names = {p: [labels[i].split(":")[-1] for i in idx] for p, idx in idx_sets.items()}
    gaps: dict[str, Any] = {p: gap_report(confidence[:, k] == 0) for k, p in enumerate(names)}
    used = sorted({i for idx in idx_sets.values() for i in idx})
    gaps["markers"] = {
        labels[i].split(":")[-1]: gap_report(np.isnan(xyz[:, i, 0]))
        for i in used
        if np.isnan(xyz[:, i, 0]).any()
    }
    notes = {
        "units": f"{units} -> m (x {UNITS_M[units]})",
        "axes": "lab frame, z up, unchanged",
        "markers": names,
        "shoulder_offset": "none (acromion marker as the shoulder point)",
        "other_shoulder": other_note,
        "gaps": gaps,
        "segment_length_m": segment_lengths(points),
    }
    return HumanMotion(
        points=points,
        confidence=confidence,
        other_shoulder=other_shoulder,
        fps=snap_fps(rate),
        arm=arm,
        source=str(path),
        source_format="c3d",
        notes=notes,
    )
