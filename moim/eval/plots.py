"""Evaluation plots (PNG, matplotlib's Agg canvas; no pyplot, no display).

Each plot function takes ``{label: Rollout}`` (the controllers run on ONE reference: the
policy, PD replay, ...) and writes one PNG atomically. Figures after the study: deviation
curves over time (its Fig. 5-3), joint-angle differences (Fig. 5-4), link-position
differences (Fig. 5-5); plus the end-effector path in 3D and the learning curve of a run.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from moim.errors import InputError
from moim.eval import metrics as M
from moim.io import atomic_write
from moim.motion.rollout import Rollout

EE = 3
DPI = 110


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | Path) -> Path:
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))


def _time(r: Rollout) -> np.ndarray:
    return np.arange(r.num_steps) * r.dt


def deviation_curves(rollouts: Mapping[str, Rollout], path: str | Path, title: str = "") -> Path:
    """End-effector error [cm], MPJPE [cm] and signed similarity [rad] against time [s]."""
    fig = _figure(9, 7)
    axes = fig.subplots(3, 1, sharex=True, squeeze=False)[:, 0]
    for label, r in rollouts.items():
        t = _time(r)
        ee = M.ee_error_series(r.site_pos[:, EE], r.ref_site_pos[:, EE])
        axes[0].plot(t, 100 * ee, lw=1, label=f"{label} (mean {100 * ee.mean():.2f} cm)")
        mp = M.mpjpe_series(r.link_pos, r.ref_link_pos)
        axes[1].plot(t, 100 * mp, lw=1, label=f"{label} (mean {100 * mp.mean():.2f} cm)")
        sim = M.similarity_series(r.qpos, r.ref_qpos)
        axes[2].plot(t, sim, lw=1, label=f"{label} (mean {sim.mean():+.3f} rad)")
    axes[0].set_ylabel("end-effector error [cm]")
    axes[1].set_ylabel("MPJPE over links [cm]")
    axes[2].set_ylabel("similarity: sum_j (q_ref - q) [rad]")
    axes[2].axhline(0.0, color="k", lw=0.5)
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(title or "deviation from the reference over time")
    return _save(fig, path)


def joint_differences(
    rollouts: Mapping[str, Rollout],
    path: str | Path,
    joint_names: Sequence[str] | None = None,
    title: str = "",
) -> Path:
    """Signed joint-angle difference ``q_ref - q`` [rad] per joint against time [s]."""
    first = next(iter(rollouts.values()))
    nj = first.qpos.shape[1]
    names = list(joint_names) if joint_names else [f"joint{j + 1}" for j in range(nj)]
    fig = _figure(10, 1.6 * nj + 1)
    axes = fig.subplots(nj, 1, sharex=True, squeeze=False)[:, 0]
    for label, r in rollouts.items():
        err = M.joint_errors(r.qpos, r.ref_qpos)
        for j, ax in enumerate(axes):
            ax.plot(_time(r), err[:, j], lw=1, label=label)
    for j, ax in enumerate(axes):
        ax.set_ylabel(f"{names[j]}\n[rad]", fontsize=8)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right", ncols=len(rollouts))
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title or "joint-angle difference q_ref - q")
    return _save(fig, path)


def link_differences(
    rollouts: Mapping[str, Rollout],
    path: str | Path,
    link_names: Sequence[str] | None = None,
    title: str = "",
) -> Path:
    """Position error ``|x_link_ref - x_link|`` [cm] per link against time [s].

    Links whose position never moves (:func:`moim.eval.metrics.moving_links`) are named in
    the title instead of drawn as flat zeros.
    """
    first = next(iter(rollouts.values()))
    nl = first.link_pos.shape[1]
    names = list(link_names) if link_names and len(link_names) == nl else None
    names = names or [f"link{i + 1}" for i in range(nl)]
    moving = np.zeros(nl, bool)
    for r in rollouts.values():
        moving |= M.moving_links(r.link_pos, r.ref_link_pos)
    shown = np.flatnonzero(moving) if moving.any() else np.arange(nl)
    fig = _figure(10, 1.6 * len(shown) + 1)
    axes = fig.subplots(len(shown), 1, sharex=True, squeeze=False)[:, 0]
    for label, r in rollouts.items():
        err = M.link_error_series(r.link_pos, r.ref_link_pos)
        for ax, i in zip(axes, shown, strict=True):
            ax.plot(_time(r), 100 * err[:, i], lw=1, label=label)
    for ax, i in zip(axes, shown, strict=True):
        ax.set_ylabel(f"{names[i]}\n[cm]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right", ncols=len(rollouts))
    axes[-1].set_xlabel("time [s]")
    static = [names[i] for i in range(nl) if i not in set(shown.tolist())]
    note = f" ({', '.join(static)}: fixed, not shown)" if static else ""
    fig.suptitle((title or "link position difference |x_link_ref - x_link|") + note)
    return _save(fig, path)


def ee_path_3d(rollouts: Mapping[str, Rollout], path: str | Path, title: str = "") -> Path:
    """End-effector paths in the robot base frame [m]: the reference and each controller."""
    fig = _figure(7, 6)
    ax = fig.add_subplot(projection="3d")
    first = next(iter(rollouts.values()))
    ref = first.ref_site_pos[:, EE]
    ax.plot(*ref.T, color="k", lw=2, alpha=0.6, label="reference")
    ax.scatter(*ref[0], color="k", s=20, marker="o")
    for label, r in rollouts.items():
        ax.plot(*r.site_pos[:, EE].T, lw=1, label=label)
    pts = np.concatenate([ref] + [r.site_pos[:, EE] for r in rollouts.values()])
    mid, half = pts.mean(axis=0), max(float(np.ptp(pts, axis=0).max()) / 2, 0.05)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=8)
    ax.set_title(title or "end-effector path (base frame; dot = start)")
    return _save(fig, path)


# ---- learning curve -------------------------------------------------------------------------

STEP_KEYS = ("num_steps", "step", "steps", "env_steps", "timestep", "total_steps")
REWARD_KEYS = ("eval/episode_reward", "episode_reward", "reward", "eval/reward")


def read_training_log(path: str | Path) -> list[dict[str, Any]]:
    """Records of a run's ``metrics.jsonl`` (one JSON object a line) or a CSV log."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "training log does not exist")
    text = path.read_text()
    if path.suffix == ".csv":
        return [dict(row) for row in csv.DictReader(text.splitlines())]
    rows = []
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as e:
            raise InputError(path, f"line {i} is not JSON: {e}") from None
    return rows


def _column(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    out = []
    for row in rows:
        try:
            out.append(float(row[key]))
        except (KeyError, TypeError, ValueError):
            out.append(np.nan)
    return np.asarray(out)


def _pick(keys: set[str], preferred: Sequence[str], match=None) -> str | None:
    for k in preferred:
        if k in keys:
            return k
    if match is not None:
        found = sorted(k for k in keys if match(k))
        return found[0] if found else None
    return None


def learning_curve(log: str | Path, path: str | Path, title: str = "") -> Path:
    """Training steps against episode reward and (when logged) end-effector error.

    Columns are found by name: steps from :data:`STEP_KEYS` (else the row number), reward
    from :data:`REWARD_KEYS` (else any key holding ``reward``), ee error from any key holding
    ``ee`` and ``err``. Missing keys leave their panel empty with a note; no rows is an error.
    """
    rows = read_training_log(log)
    if not rows:
        raise InputError(log, "training log has no records")
    keys: set[str] = set().union(*(r.keys() for r in rows))
    step_key = _pick(keys, STEP_KEYS)
    x = _column(rows, step_key) if step_key else np.arange(len(rows), dtype=float)
    reward_key = _pick(keys, REWARD_KEYS, lambda k: "reward" in k and "std" not in k)
    ee_key = _pick(keys, (), lambda k: "ee" in k.lower() and "err" in k.lower())
    fig = _figure(8, 6)
    axes = fig.subplots(2, 1, sharex=True, squeeze=False)[:, 0]
    for ax, key, scale, unit in ((axes[0], reward_key, 1.0, ""), (axes[1], ee_key, 100.0, " [cm]")):
        if key is None:
            ax.text(0.5, 0.5, "not logged", ha="center", va="center", transform=ax.transAxes)
            continue
        y = _column(rows, key)
        ok = np.isfinite(x) & np.isfinite(y)
        ax.plot(x[ok], scale * y[ok], marker="." if ok.sum() < 200 else None, lw=1)
        ax.set_ylabel(f"{key} x 100{unit}" if unit else key)
        ax.grid(alpha=0.3)
    if reward_key is None:
        axes[0].set_ylabel("reward")
    if ee_key is None:
        axes[1].set_ylabel("end-effector error")
    axes[1].set_xlabel(step_key or "record")
    fig.suptitle(title or f"learning curve ({Path(log).name})")
    return _save(fig, path)
