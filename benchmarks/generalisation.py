"""The generalisation protocol: train on a set of motions, evaluate on motions never trained on.

    python benchmarks/generalisation.py prepare [--dir out/generalisation/refs]
    python benchmarks/generalisation.py references {eight,three,fourteen,unseen} [--dir ...]
    python benchmarks/generalisation.py evaluate --run RUN [--study-run RUN]
        [--train-set {eight,three,fourteen}] [--out DIR]
    python benchmarks/generalisation.py table out/generalisation/unseen/metrics.json

``prepare`` retargets (improved mode) every motion of :mod:`moim.eval.protocol` from the
bundled samples: training = the study's video sample + DeepMimic dance_a + dance_b (the set
``three``) and DeepMimic punch, kick, run, spin, spinkick (with the three: ``eight``, the
shipped policy's set; with the eight and the six whole-body DeepMimic clips: ``fourteen``);
unseen = the C3D box lift, the BVH jump, DeepMimic walk and jump, and the two bundled videos
(``moim extract`` first). Files that exist are kept.

``references`` prints the reference files of a training set or of the unseen motions on one
line (made when missing), for ``moim train --reference``.

``evaluate`` runs ``python -m moim.eval`` of RUN on its training set's and the unseen motions,
with the PD-replay baseline and, with ``--study-run``, the policy trained with the study's
configuration (references resampled to each policy's control period), and prints a Markdown
table per source beside the study's Table 5.2, and one of the robot against the person
(slow-down, tracking beside PD replay, wrist and elbow to the person); ``table`` prints that
one for an evaluation's ``metrics.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from moim.eval.protocol import STUDY_TABLE, TRAIN_SETS, UNSEEN, prepare  # noqa: E402


def _shown(path: Path) -> Path:
    """``path`` relative to the working folder when inside it (as a run folder records it)."""
    try:
        return path.resolve().relative_to(Path.cwd())
    except ValueError:
        return path


def moim(*args: str) -> None:
    cmd = [sys.executable, "-m", "moim.cli", *args]
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def table(metrics: dict, names: list[str], controllers: list[str]) -> str:
    rows = [
        "| motion | " + " | ".join(f"{c} ee [cm] | {c} MPJPE [cm]" for c in controllers) + " |",
        "|---|" + "---|---|" * len(controllers),
    ]
    for n in [*names, "overall"]:
        cells = []
        for c in controllers:
            per = metrics["controllers"][c]
            m = per["overall"] if n == "overall" else per["per_reference"].get(n)
            if m is None:
                cells += ["-", "-"]
                continue
            cells += [f"{100 * m['delta_end_eff_m']:.2f}", f"{100 * m['delta_mpjpe_m']:.2f}"]
        rows.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def person_table(metrics: dict, names: list[str] | None = None) -> str:
    """Per motion: the slow-down, the policy's tracking beside PD replay's, and the robot
    against the person (the ``person`` blocks of ``python -m moim.eval``'s metrics.json)."""
    pol, pd = metrics["controllers"]["policy"], metrics["controllers"].get("pd_replay")
    names = names or list(pol["per_reference"])
    rows = [
        "| motion | slow-down | policy ee [cm] | PD replay ee [cm] | x lower | worst frame [cm] "
        "| jitter ratio | robot-person wrist mean / p95 [cm] | reference-person wrist [cm] "
        "| robot-person elbow [cm] | cos upper arm / forearm |",
        "|---|" + "---|" * 10,
    ]
    for n in [*names, "overall"]:
        p = pol["overall"] if n == "overall" else pol["per_reference"][n]
        r = None if pd is None else (pd["overall"] if n == "overall" else pd["per_reference"][n])
        h = p.get("person")
        if h is None:
            continue
        base = "-" if r is None else f"{100 * r['delta_end_eff_m']:.2f}"
        ratio = "-" if r is None else f"{r['delta_end_eff_m'] / p['delta_end_eff_m']:.1f}"
        jitter = "-" if p["jitter_ratio"] is None else f"{p['jitter_ratio']:.2f}"
        rows.append(
            f"| {n} | {h['slowdown']['overall']:.2f} | {100 * p['delta_end_eff_m']:.2f} | {base} "
            f"| {ratio} | {100 * p['max_ee_error_m']:.2f} | {jitter} "
            f"| {100 * h['wrist_error_m']['mean']:.2f} / {100 * h['wrist_error_m']['p95']:.2f} "
            f"| {100 * h['reference_wrist_error_m']['mean']:.2f} "
            f"| {100 * h['elbow_error_m']['mean']:.2f} "
            f"| {h['upper_arm_cos']['mean']:.3f} / {h['forearm_cos']['mean']:.3f} |"
        )
    return "\n".join(rows)


def evaluate(args: argparse.Namespace) -> None:
    splits = (("train", list(TRAIN_SETS[args.train_set])), ("unseen", list(UNSEEN)))
    refs = prepare(args.dir, [n for _, names in splits for n in names])
    results = {}
    for split, names in splits:
        out = args.out / split
        baselines = "replay" + (f",study_run={args.study_run}" if args.study_run else "")
        moim(
            "eval",
            "--run",
            str(args.run),
            "--reference",
            *[str(refs[n]) for n in names],
            "--baselines",
            baselines,
            "--resample",
            "--out",
            str(out),
            *([] if args.video else ["--no-video"]),
        )
        metrics = json.loads((out / "metrics.json").read_text())
        controllers = [
            c for c in ("policy", "pd_replay", "study_run") if c in metrics["controllers"]
        ]
        results[split] = table(metrics, names, controllers) + "\n\n" + person_table(metrics, names)
    study = ", ".join(
        f"{k}: " + " / ".join(f"{100 * v:.1f}" for v in vals) + " cm"
        for k, vals in STUDY_TABLE.items()
    )
    text = (
        f"Training motions:\n\n{results['train']}\n\nUnseen motions:\n\n{results['unseen']}\n\n"
        f"Study Table 5.2: {study}\n"
    )
    (args.out / "table.md").write_text(text)
    print(text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("prepare", help="retarget the protocol's motions")
    p.add_argument("--dir", type=Path, default=ROOT / "out" / "generalisation" / "refs")
    r = sub.add_parser("references", help="print the reference files of a set of motions")
    r.add_argument("motions", choices=[*TRAIN_SETS, "unseen"])
    r.add_argument("--dir", type=Path, default=ROOT / "out" / "generalisation" / "refs")
    e = sub.add_parser("evaluate", help="evaluate a run on training and unseen motions")
    e.add_argument("--run", type=Path, required=True)
    e.add_argument("--study-run", type=Path)
    e.add_argument(
        "--train-set",
        choices=list(TRAIN_SETS),
        default="eight",
        help="the motions RUN (and --study-run) trained on (default: eight, the shipped policy's)",
    )
    e.add_argument("--dir", type=Path, default=ROOT / "out" / "generalisation" / "refs")
    e.add_argument("--out", type=Path, default=ROOT / "out" / "generalisation")
    e.add_argument("--video", action="store_true", help="also render videos (slow on CPU)")
    t = sub.add_parser("table", help="the robot-vs-person table of an evaluation's metrics.json")
    t.add_argument("metrics", type=Path)
    args = ap.parse_args()
    if args.cmd == "table":
        print(person_table(json.loads(args.metrics.read_text())))
        return 0
    if args.cmd == "prepare":
        for name, path in prepare(args.dir).items():
            print(f"{name}: {path}")
    elif args.cmd == "references":
        names = list(UNSEEN if args.motions == "unseen" else TRAIN_SETS[args.motions])
        refs = prepare(args.dir, names)
        print(*(_shown(refs[n]) for n in names))
    else:
        evaluate(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
