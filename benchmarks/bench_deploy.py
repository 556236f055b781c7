"""Deployment benchmarks: the moim.deploy step time, and the cross-simulator table.

    python benchmarks/bench_deploy.py step [--run RUN] [--steps 20000] [--core 0]
    python benchmarks/bench_deploy.py table [--run RUN] [--out out/bench_deploy] [--sims ...]

``step``: one :meth:`moim.deploy.Controller.step` (observation with NumPy forward kinematics
+ normaliser + ONNX policy on onnxruntime with one thread + servo targets) on the bundled
sample, the process pinned to one CPU core; per-step wall times (median, 99th percentile,
max), and the observation and policy parts alone.

``table``: ``python -m moim.eval`` of the shipped policy on the unseen motions of
:mod:`moim.eval.protocol` (made by ``benchmarks/generalisation.py prepare`` when missing) with
PD replay, in MJX, MuJoCo C and PyBullet, nominal and with 20 ms latency and +-20 % servo
gains (kp and kv together x0.8 and x1.2, and an independent factor in [0.8, 1.2] per joint
and gain); a Markdown table of the end-effector errors.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SHIPPED = ROOT / "data" / "policies" / "iiwa14_improved_general"
LATENCY = "deploy.latency_s=0.02"
CONDITIONS = {  # name -> deploy overrides
    "nominal": [],
    "20 ms latency": [LATENCY],
    "20 ms, gains x0.8": [LATENCY, "deploy.kp_scale=0.8", "deploy.kv_scale=0.8"],
    "20 ms, gains x1.2": [LATENCY, "deploy.kp_scale=1.2", "deploy.kv_scale=1.2"],
    "20 ms, gains x[0.8, 1.2] per joint": [LATENCY, "deploy.gain_error=0.2"],
}
EXTRA = {  # (sim, name) -> overrides: PyBullet's own stiff position servo
    ("pybullet", "nominal, PyBullet position servo"): ["deploy.pybullet_servo=position"],
    ("pybullet", "20 ms, gains x0.8, PyBullet position servo"): [
        "deploy.pybullet_servo=position",
        *CONDITIONS["20 ms, gains x0.8"],
    ],
}


def bench_step(args: argparse.Namespace) -> None:
    import tempfile

    import numpy as np

    from moim.deploy import Controller, load_policy
    from moim.export.policy import export_policy
    from moim.motion.reference import ReferenceMotion
    from moim.paths import SAMPLES_DIR

    os.sched_setaffinity(0, {args.core})
    with tempfile.TemporaryDirectory() as tmp:
        folder = export_policy(args.run, Path(tmp) / "policy")
        policy = load_policy(folder, threads=1)
        ref = ReferenceMotion.load(SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz")
        ctrl = Controller(policy, ref.qpos, ref.qvel)
        rng = np.random.default_rng(0)
        n, rows = args.steps, ref.num_frames - 1
        # measurements: the reference with tracking-sized errors (1 mrad, 10 mrad/s), the
        # sample played again from its start whenever it ends
        qs = ref.qpos[1:] + 1e-3 * rng.standard_normal((rows, ref.qpos.shape[1]))
        dqs = ref.qvel[1:] + 1e-2 * rng.standard_normal((rows, ref.qpos.shape[1]))
        for k in range(200):  # warm-up: onnxruntime allocates on its first runs
            ctrl.step(qs[k % rows], dqs[k % rows])
        ctrl.reset()
        times = np.empty(n)
        for k in range(n):
            if ctrl.done:
                ctrl.reset()
            i = k % rows
            t0 = time.perf_counter()
            ctrl.step(qs[i], dqs[i])
            times[k] = time.perf_counter() - t0
        obs_t = np.empty(2000)
        act_t = np.empty(2000)
        obs = ctrl.observation(qs[0], dqs[0])
        for k in range(2000):
            t0 = time.perf_counter()
            ctrl.observation(qs[k % rows], dqs[k % rows])
            t1 = time.perf_counter()
            policy.act(obs)
            obs_t[k], act_t[k] = t1 - t0, time.perf_counter() - t1
    us = 1e6
    print(f"moim.deploy step on core {args.core} ({os.cpu_count()} cores here), {n} steps:")
    print(
        f"  step: median {us * np.median(times):.1f} us, p99 {us * np.percentile(times, 99):.1f} "
        f"us, max {us * times.max():.1f} us (target <= 200 us)"
    )
    print(
        f"  parts (median of 2000): observation {us * np.median(obs_t):.1f} us, "
        f"normaliser + ONNX policy {us * np.median(act_t):.1f} us"
    )


def run_eval(run: Path, sim: str, refs: list[Path], out: Path, sets: list[str]) -> dict:
    cmd = [sys.executable, "-m", "moim.eval", "--run", str(run), "--sim", sim, "--no-video"]
    cmd += ["--out", str(out), "--reference", *map(str, refs)]
    for s in sets:
        cmd += ["--set", s]
    print("+", " ".join(cmd), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    metrics = json.loads((out / "metrics.json").read_text())
    metrics["wall_s"] = time.perf_counter() - t0
    return metrics


def bench_table(args: argparse.Namespace) -> None:
    from moim.eval.protocol import UNSEEN, prepare

    refs = list(prepare(args.refs, list(UNSEEN)).values())
    rows = []
    for sim in args.sims:
        conds = dict(CONDITIONS)
        conds.update({n: s for (s_, n), s in EXTRA.items() if s_ == sim})
        if args.conditions:
            conds = {n: s for n, s in conds.items() if n in args.conditions}
        for name, sets in conds.items():
            slug = "".join(c if c.isalnum() else "_" for c in name).strip("_")
            m = run_eval(args.run, sim, refs, args.out / f"{sim}_{slug}", sets)
            pol, rep = m["controllers"]["policy"], m["controllers"]["pd_replay"]
            per = pol["per_reference"]
            rows.append(
                (
                    sim,
                    name,
                    100 * pol["overall"]["delta_end_eff_m"],
                    100 * max(v["delta_end_eff_m"] for v in per.values()),
                    100 * rep["overall"]["delta_end_eff_m"],
                    pol["overall"]["jerk_rms_rad_s3"],
                    m["wall_s"],
                )
            )
            print(
                f"{sim:9s} {name:45s} policy {rows[-1][2]:.3f} cm (worst motion "
                f"{rows[-1][3]:.3f}), PD replay {rows[-1][4]:.3f} cm, jerk {rows[-1][5]:.0f}",
                flush=True,
            )
    print(
        "\n| simulator | condition | policy ee [cm] | worst motion [cm] | PD replay ee [cm] "
        "| policy jerk [rad/s^3] | eval wall [s] |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r[0]} | {r[1]} | {r[2]:.3f} | {r[3]:.3f} | {r[4]:.3f} | {r[5]:.0f} | {r[6]:.0f} |"
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="what", required=True)
    s = sub.add_parser("step")
    s.add_argument("--run", type=Path, default=SHIPPED)
    s.add_argument("--steps", type=int, default=20000)
    s.add_argument("--core", type=int, default=0)
    t = sub.add_parser("table")
    t.add_argument("--run", type=Path, default=SHIPPED)
    t.add_argument("--out", type=Path, default=ROOT / "out" / "bench_deploy")
    t.add_argument("--refs", type=Path, default=ROOT / "out" / "generalisation" / "refs")
    t.add_argument("--sims", nargs="+", default=["mjx", "mujoco", "pybullet"])
    t.add_argument(
        "--conditions", nargs="+", default=None, help="names of CONDITIONS/EXTRA to run (all)"
    )
    args = p.parse_args()
    bench_step(args) if args.what == "step" else bench_table(args)


if __name__ == "__main__":
    main()
