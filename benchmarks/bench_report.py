"""report.html of the bundled sample: time to write it, its size, and in headless Chromium
(SwiftShader WebGL) the time to open and draw it and the replay's frame rate.

    python -m moim.eval --no-video --out runs/eval/sample     # once: the shipped policy
    python benchmarks/bench_report.py --eval runs/eval/sample [--repeats 3]

``--eval`` is an evaluation folder of the bundled sample with its ``rollouts/`` (an
evaluation of a policy keeps them); without it the controllers are the reference itself
and the reference delayed by 3 rows (FK only), which cost the page the same. The write time
is ``write_report_page`` alone (what ``python -m moim.eval`` adds after metrics.json and the
plots). Open-and-draw: from ``Page.navigate`` of the file to the replay's first frame drawn.
Frame rate: frames the replay draws per second while it plays (ghost, person and floor
shown), over the last 120 frames after 5 s of play at 4x; beside it the CPU time Chromium
spends per frame (all its processes), which depends less on what else the machine runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--eval", type=Path, default=None, help="evaluation folder of the sample")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()

    import numpy as np

    from moim.eval.kinematic import kinematic_rollout
    from moim.eval.protocol import SAMPLE_REFERENCE
    from moim.eval.report import build_report
    from moim.eval.report_page import write_report_page
    from moim.motion.reference import ReferenceMotion
    from moim.motion.rollout import Rollout
    from moim.robots import get_robot
    from moim.viewer.browser import Chromium, find_chromium

    ref = ReferenceMotion.load(SAMPLE_REFERENCE)
    name = SAMPLE_REFERENCE.stem
    spec = get_robot(ref.robot)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        if args.eval is not None:
            report = json.loads((args.eval / "metrics.json").read_text())
            controllers = {
                c: {name: Rollout.load(args.eval / "rollouts" / c / f"{name}.npz")}
                for c in report["controllers"]
            }
            for rel in report.get("artifacts", {}).get("plots", []):
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                (out / rel).write_bytes((args.eval / rel).read_bytes())
        else:
            late = np.concatenate([ref.qpos[:1].repeat(3, axis=0), ref.qpos[:-3]])
            controllers = {
                "policy": {name: kinematic_rollout(ref, late)},
                "pd_replay": {name: kinematic_rollout(ref, ref.qpos)},
            }
            report = build_report(controllers, joint_names=spec.joints)
        rows = {c: per[name].num_steps for c, per in controllers.items()}
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            page = write_report_page(out, report, controllers, {name: ref}, spec)
            times.append(time.perf_counter() - t0)
        size = page.stat().st_size
        print(f"controllers (rows): {rows}")
        print(
            f"write report.html: median {statistics.median(times):.2f} s "
            f"(min {min(times):.2f}, max {max(times):.2f}, {args.repeats} runs); "
            f"size {size / 1e6:.2f} MB"
        )
        if find_chromium() is None:
            print("no Chromium: browser figures skipped")
            return
        opened, fps, cpu_ms = [], [], []
        for _ in range(args.repeats):
            with Chromium(1280, 900) as b:
                t0 = time.perf_counter()
                b.navigate(page.as_uri())
                b.wait_for("window.moimReplay && window.moimReplay.framesDrawn > 0", 60, 0.01)
                opened.append(time.perf_counter() - t0)
                phases = b.evaluate(
                    "(() => { const s = window.moimReplay.state(); const n = "
                    "performance.getEntriesByType('navigation')[0]; return [n.responseEnd, "
                    "s.startMs, s.builtMs, s.firstDrawMs]; })()"
                )
                read, start, built, first = phases
                print(
                    f"  in the page [ms since navigation]: file read {read:.0f}, script start "
                    f"{start:.0f}, scene built {built:.0f}, first frame {first:.0f}"
                )
                b.evaluate("document.getElementById('replay').scrollIntoView()")
                b.evaluate("window.moimReplay.speed = 4; window.moimReplay.play(true)")
                time.sleep(1)
                c0, f0 = b.cpu_seconds(), b.evaluate("window.moimReplay.framesDrawn")
                time.sleep(4)
                c1, f1 = b.cpu_seconds(), b.evaluate("window.moimReplay.framesDrawn")
                fps.append(b.evaluate("window.moimReplay.fps()"))
                cpu_ms.append(1000 * (c1 - c0) / max(f1 - f0, 1))
                errors = b.console_errors()
                software = b.evaluate("window.moimReplay.software")
        print(
            f"Chromium open and draw: median {statistics.median(opened):.2f} s "
            f"(min {min(opened):.2f}, max {max(opened):.2f}); replay frame rate: median "
            f"{statistics.median(fps):.1f} frames/s (min {min(fps):.1f}, max {max(fps):.1f}); "
            f"software GL: {software}; console errors: {len(errors)}"
        )
        print(
            f"Chromium CPU time per replay frame (all its processes): median "
            f"{statistics.median(cpu_ms):.0f} ms (min {min(cpu_ms):.0f}, max {max(cpu_ms):.0f}); "
            f"load average while measured: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
        )


if __name__ == "__main__":
    main()
