"""The pace benchmark: how much slower than the person each clip plays, and at what error.

    python benchmarks/bench_pace.py [--clips NAME ...] [--json out/pace/pace.json]

For every motion of the generalisation protocol (:mod:`moim.eval.protocol`: the bundled video
sample, the fourteen DeepMimic training clips, the six unseen motions; videos are extracted
once with ``moim extract`` and cached in ``out/pace/motions/``), improved retargeting at:

* ``--pace fastest`` (the default: time-optimal retiming), its slow-down (overall and the
  slowest one-second stretch), the reference against the rescaled person (wrist mean / p95 on
  reachable rows, elbow mean, upper-arm and forearm cosine means), the largest speed and
  acceleration ratio to the limits, the rows where a joint runs at its limits, IK frames/s;
* fixed paces ``x1 (realtime), x1.25, x1.5, x2, x2.5, x3, x4, x5, x6, x8``, swept upward until
  the wrist goal holds: the **lower bound**, the smallest uniform slow-down at which the
  clip meets the goal (wrist mean <= 2 cm and p95 <= 5 cm on reachable rows);
* the physical reason where a clip needs a slow-down: the peak joint speed an unconstrained
  IK pass at the person's pace asks for, as a multiple of that joint's limit.

Prints a Markdown table; ``--json`` keeps every number.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from moim.eval.protocol import TRAIN_SETS, UNSEEN  # noqa: E402
from moim.motion.human import HumanMotion  # noqa: E402
from moim.retarget import retarget  # noqa: E402

SWEEP = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)
GOAL_MEAN_M, GOAL_P95_M = 0.02, 0.05


def motions(names: list[str] | None, cache: Path) -> dict[str, HumanMotion]:
    """The protocol's human motions (videos extracted once into ``cache``)."""
    from moim.sources import load_motion

    sources = {**TRAIN_SETS["fourteen"], **UNSEEN}
    out = {}
    for name in names or list(sources):
        src = sources[name]
        if src.suffix == ".mp4":
            cached = cache / f"{name}.npz"
            if not cached.exists():
                from moim.pose.extract import extract_video

                cache.mkdir(parents=True, exist_ok=True)
                extract_video(src, progress=False).motion.save(cached)
            out[name] = HumanMotion.load(cached)
        else:
            out[name] = load_motion(src)
    return out


def meets_goal(q: dict) -> bool:
    w = q["wrist_error_reachable_m"]
    return bool(w["mean"] <= GOAL_MEAN_M and w["p95"] <= GOAL_P95_M)


def summary(q: dict) -> dict:
    """The quality report's numbers this benchmark shows."""
    w, c = q["wrist_error_reachable_m"], q["segment_cosine"]
    return {
        "slowdown": q["slowdown"]["overall"],
        "slowest_stretch": q["slowdown"]["max"],
        "rows": q["rows"],
        "reachable_fraction": q["reachable_fraction"],
        "wrist_mean_m": w["mean"],
        "wrist_p95_m": w["p95"],
        "wrist_max_m": w["max"],
        "elbow_mean_m": q["elbow_error_m"]["mean"],
        "upper_arm_cos": c["upper_arm"]["mean"],
        "forearm_cos": c["forearm"]["mean"],
        "max_speed_ratio": q["max_speed_ratio"],
        "max_acc_ratio": q["max_acc_ratio"],
        "limit_violation_rad": q["max_limit_violation_rad"],
        "rows_at_joint_limits": q["rows_at_joint_limits"],
        "meets_goal": meets_goal(q),
    }


def person_speed_ratio(motion: HumanMotion) -> float:
    """Peak over joints of (peak joint speed of an unconstrained IK at the person's pace) /
    (that joint's speed limit), from the "uniform" rule's probe (its slow-down before the cap)."""
    ref = retarget(
        motion,
        "improved",
        overrides={
            "timing.rule": "uniform",
            "timing.max_time_scale": 1000.0,
            "timing.speed_margin": 1.0,
            "quality.compare_unsmoothed": False,
        },
    )
    return float(ref.quality["time_scale"])


def bench_clip(motion: HumanMotion) -> dict:
    stats: dict = {}
    t0 = time.perf_counter()
    ref = retarget(motion, "improved", stats=stats)
    row = {
        "source_s": (motion.num_frames - 1) / motion.fps,
        "fastest": summary(ref.quality),
        "wall_s": time.perf_counter() - t0,
        "ik_frames_per_s": stats["ik_frames"] / stats["ik_seconds"],
        "sweep": {},
        "lower_bound": None,
    }
    for factor in SWEEP:
        q = retarget(
            motion,
            "improved",
            overrides={"timing.pace": f"x{factor:g}", "quality.compare_unsmoothed": False},
        ).quality
        row["sweep"][f"x{factor:g}"] = summary(q)
        if meets_goal(q):
            row["lower_bound"] = factor
            break
    row["person_speed_ratio"] = person_speed_ratio(motion)
    return row


def table(rows: dict[str, dict]) -> str:
    head = (
        "| clip | source [s] | slow-down (fastest) | slowest stretch | lower bound (uniform) "
        "| wrist mean / p95 [cm] | elbow [cm] | cos upper / fore | max v, a / limit "
        "| goal | person needs x limit | IK frames/s |\n|---|" + "---|" * 11
    )
    lines = [head]
    for name, r in rows.items():
        f = r["fastest"]
        lb = "> 8" if r["lower_bound"] is None else f"{r['lower_bound']:g}"
        lines.append(
            f"| {name} | {r['source_s']:.1f} | {f['slowdown']:.2f} | {f['slowest_stretch']:.2f} "
            f"| {lb} | {100 * f['wrist_mean_m']:.2f} / {100 * f['wrist_p95_m']:.2f} "
            f"| {100 * f['elbow_mean_m']:.2f} | {f['upper_arm_cos']:.3f} / {f['forearm_cos']:.3f} "
            f"| {f['max_speed_ratio']:.2f}, {f['max_acc_ratio']:.2f} "
            f"| {'yes' if f['meets_goal'] else 'no'} | {r['person_speed_ratio']:.1f} "
            f"| {r['ik_frames_per_s']:.0f} |"
        )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", nargs="+", default=None, help="protocol motion names (default all)")
    ap.add_argument("--json", type=Path, default=ROOT / "out" / "pace" / "pace.json")
    args = ap.parse_args()
    rows = {}
    for name, motion in motions(args.clips, ROOT / "out" / "pace" / "motions").items():
        rows[name] = bench_clip(motion)
        print(f"{name}: {json.dumps(rows[name]['fastest'])}", flush=True)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(rows, indent=1))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
