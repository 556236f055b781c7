"""``python -m moim.eval --run GRASP_RUN``: grasp-and-carry evaluation of a grasp policy.

Runs the policy and the replay baseline (zero residual; the gripper follows the reference
hand state) on ``--episodes`` held-out object placements (:mod:`moim.grasp.evaluate`) and
writes to ``--out``:

- ``metrics.json``: per controller the success, grasp and drop rates, tracking error while
  carrying, overall tracking error and placement error; per-episode values of the policy;
  the goals (success >= 90 %, carry tracking error <= 2 cm) and whether they are met;
- ``videos/grasp.mp4``: the first held-out episode the policy carried successfully (or, if
  none, its first episode), with that episode's object and table.
"""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

GOALS = {"success_rate_min": 0.9, "carry_ee_error_max_m": 0.02}


def run_references(run_path: Path, given: list[Path] | None) -> list[Path]:
    """--reference, else the run's own references.json (when its files exist), else the
    bundled box lift."""
    from moim.train.cli import GRASP_REFERENCE

    if given:
        return list(given)
    listed = run_path / "references.json"
    if listed.is_file():
        from moim.train.trainer import read_reference_entries

        # the reference files trained on; runs made before references.json recorded them
        # list the motions they were made from (used when they are reference files)
        entries = read_reference_entries(listed)
        paths = [Path(e["path"] or e["source"] or "") for e in entries]
        if paths and all(p.suffix == ".npz" and p.is_file() for p in paths):
            return paths
    return [GRASP_REFERENCE]


def run_grasp(args: argparse.Namespace, run_path: Path) -> int:
    from moim import __version__
    from moim.config import apply_overrides
    from moim.eval.cli import check_reference_dts, clear_earlier_evaluation, note_ignored_robot
    from moim.eval.render import RenderUnavailable, VideoConfig
    from moim.grasp.evaluate import EVAL_SEED, evaluate, make_eval_env, summary_line
    from moim.grasp.render import object_params, render_episode
    from moim.io import check_output_dir, write_json
    from moim.paths import RUNS_DIR
    from moim.sources.study_reference import load_any_reference
    from moim.train.policy_io import load_policy

    out = check_output_dir(args.out or RUNS_DIR / "eval" / run_path.name)  # before any work
    policy_fn, config = load_policy(run_path)
    note_ignored_robot(args, str(config.env.robot))
    ref_paths = run_references(run_path, args.reference)
    refs = [load_any_reference(p) for p in ref_paths]
    env_cfg = config.env
    if args.resample:
        env_cfg = apply_overrides(env_cfg, {"reference.resample": True})
    check_reference_dts(run_path, env_cfg, refs, ref_paths)
    env = make_eval_env(env_cfg, refs)
    results: dict[str, Any] = {}
    per_episode: dict[str, Any] = {}
    rollout = None
    for label, pol in (("policy", policy_fn), ("replay", None)):
        summary, m, r = evaluate(env, pol, args.episodes, EVAL_SEED)
        results[label] = summary
        if label == "policy":
            per_episode = {k: np.asarray(v, float).tolist() for k, v in m.items()}
            rollout = (m, r)
    pol = results["policy"]
    carry = pol["carry_ee_error_m"]
    goals = {
        **GOALS,
        "success_met": pol["success_rate"] >= GOALS["success_rate_min"],
        "carry_met": carry is not None and carry <= GOALS["carry_ee_error_max_m"],
    }
    lines = [summary_line(label, s) for label, s in results.items()]
    lines.append(
        "goals (success >= 90%, carry error <= 2 cm): "
        + ("met" if goals["success_met"] and goals["carry_met"] else "not met")
    )
    report: dict[str, Any] = {
        "task": "grasp",
        "meta": {
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "moim_version": __version__,
            "command": " ".join(sys.argv),
            "run": str(run_path),
            "references": [str(p) for p in ref_paths],
            "episodes": args.episodes,
            "seed": EVAL_SEED,
            "eval_lead_frames": int(config.env.reference.get("eval_lead_frames", 0)),
            "control_dt_s": env.dt,
        },
        "controllers": results,
        "policy_episodes": per_episode,
        "goals": goals,
        "summary": lines,
    }
    clear_earlier_evaluation(out)
    write_json(out / "metrics.json", report)
    video: dict[str, Any] = {"status": "skipped", "reason": "--no-video"}
    if args.video and rollout is not None:
        m, r = rollout
        ok = np.flatnonzero(m["success"])
        i = int(ok[0]) if ok.size else 0
        steps = max(int(m["steps"][i]), 1)
        qpos = np.concatenate([r["qpos0"][i][None], r["qpos"][i][:steps]])
        params = object_params(
            str(config.env.object.shape),
            r["obj_size"][i],
            float(r["obj_mass"][i]),
            float(r["obj_friction"][i]),
        )
        w, h = (int(v) for v in args.video_size.lower().split("x"))
        cfg = VideoConfig(width=w, height=h, max_fps=args.video_fps, high_quality=args.video_hq)
        caption = f"held-out placement {i}: " + ("carried" if ok.size else "not carried")
        try:
            video = {
                "status": "written",
                "episode": i,
                "success": bool(ok.size),
                **render_episode(
                    qpos,
                    env.dt,
                    params,
                    float(r["table_z"][i]),
                    out / "videos" / "grasp.mp4",
                    cfg,
                    caption,
                ),
            }
            video["path"] = str(Path(video["path"]).relative_to(out))
        except RenderUnavailable as e:
            video = {"status": "skipped", "reason": str(e)}
    report["artifacts"] = {"video": video}
    write_json(out / "metrics.json", report)
    for line in lines:
        print(line)
    if video["status"] != "written" and args.video:
        print(f"video skipped: {video['reason']}", file=sys.stderr)
    print(f"wrote {out / 'metrics.json'}")
    return 0
