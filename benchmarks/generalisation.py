"""The generalisation protocol: train on three motions, evaluate on motions never trained on.

    python benchmarks/generalisation.py prepare [--dir out/generalisation/refs]
    python benchmarks/generalisation.py evaluate --run RUN [--study-run RUN] [--out DIR]

``prepare`` retargets (improved mode) every motion of :mod:`moim.eval.protocol` from the
bundled samples: training = the study's video sample + DeepMimic dance_a + dance_b; unseen =
the C3D box lift, the BVH jump, DeepMimic walk and jump, and the two bundled videos
(``moim extract`` first). Files that exist are kept.

``evaluate`` runs ``python -m moim.eval`` of RUN on the training and the unseen motions,
with the PD-replay baseline and, with ``--study-run``, the policy trained with the study's
configuration (references resampled to each policy's control period), and prints a Markdown
table per source beside the study's Table 5.2.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from moim.eval.protocol import STUDY_TABLE, TRAIN, UNSEEN, prepare  # noqa: E402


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


def evaluate(args: argparse.Namespace) -> None:
    refs = prepare(args.dir)
    results = {}
    for split, names in (("train", list(TRAIN)), ("unseen", list(UNSEEN))):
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
        results[split] = table(metrics, names, controllers)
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
    e = sub.add_parser("evaluate", help="evaluate a run on training and unseen motions")
    e.add_argument("--run", type=Path, required=True)
    e.add_argument("--study-run", type=Path)
    e.add_argument("--dir", type=Path, default=ROOT / "out" / "generalisation" / "refs")
    e.add_argument("--out", type=Path, default=ROOT / "out" / "generalisation")
    e.add_argument("--video", action="store_true", help="also render videos (slow on CPU)")
    args = ap.parse_args()
    if args.cmd == "prepare":
        for name, path in prepare(args.dir).items():
            print(f"{name}: {path}")
    else:
        evaluate(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
