"""Writes reward_ablations.ipynb (unexecuted); `make ablations` executes it in place.

Kept as a script so that the notebook's code is reviewable as plain Python.
"""

from pathlib import Path

import nbformat as nbf

HERE = Path(__file__).resolve().parent

cells = [
    nbf.v4.new_markdown_cell(
        """# Reward ablations: which terms does tracking of unseen motions need?

**Question.** moim's default reward is five bounded kernel terms (joint position, joint
velocity, end-effector, elbow/wrist links, action rate). Which of them matter, how does the
study's own reward compare under the same environment, and does the study's action smoothing
(0.03) help? And does training on joint-offset copies of the references
(`env.reference.augment_copies`, on by default) help on motions never seen?

**Protocol.** Every variant is a config override of the improved preset (`moim.train`
config), trained with the same budget and seed on the protocol's training motions
(`moim.eval.protocol.TRAIN`: the study's sample, DeepMimic dance_a and dance_b) and
evaluated by `python -m moim.eval` on the unseen motions (`moim.eval.protocol.UNSEEN`),
beside the PD-replay baseline. Set `MOIM_ABLATION_TINY=1` for a smoke run (the test suite
does); the committed outputs are the full run stated below."""
    ),
    nbf.v4.new_code_cell(
        """import os

from moim.train.runtime import configure

configure("cpu" if os.environ.get("MOIM_ABLATION_BACKEND", "cpu") == "cpu" else "gpu")

import json
import time
from pathlib import Path

import jax
import matplotlib.pyplot as plt
import numpy as np

from moim import compat
from moim.eval import cli as eval_cli
from moim.eval.protocol import TRAIN, UNSEEN, prepare
from moim.train.config import default_config
from moim.train.trainer import train

compat.install()
TINY = os.environ.get("MOIM_ABLATION_TINY") == "1"
OUT = Path(os.environ.get("MOIM_ABLATION_OUT", "../out/ablations")).resolve()
BUDGET = 4096 if TINY else 500_000  # env steps per variant
SEED = 0
print(jax.devices()[0].device_kind, "budget", BUDGET, "->", OUT)"""
    ),
    nbf.v4.new_code_cell(
        """# The variants: config overrides of the improved preset (nothing else changes).
STUDY_REWARD = {
    "env.reward.kind": "study",
    "env.reward.scales.joint_pos": 1.0,
    "env.reward.scales.joint_vel": 0.1,
    "env.reward.scales.ee_pos": 100.0,
    "env.reward.scales.links": 0.0,
    "env.reward.scales.action_rate": 0.0,
    "env.reward.joint_weights": [0.1, 10.0, 1.0, 1.0, 10.0, 10.0, 1.0],
    "ppo.reward_scaling": 0.01,  # the study preset's: its reward is ~100x larger per step
}
VARIANTS = {
    "bounded (default)": {},
    "study reward": STUDY_REWARD,
    "no joint velocity": {"env.reward.scales.joint_vel": 0.0},
    "no end-effector": {"env.reward.scales.ee_pos": 0.0},
    "study action smoothing 0.03": {"env.action.smoothing": 0.03},
    "no offset augmentation": {"env.reference.augment_copies": 0},
}
TINY_SETTINGS = {
    "ppo.num_envs": 8, "ppo.batch_size": 8, "ppo.num_minibatches": 4, "ppo.unroll_length": 8,
    "ppo.num_updates_per_batch": 1, "ppo.num_eval_envs": 4, "env.episode_length": 16,
    "train.log_every": 1024, "ppo.network.policy_hidden_layer_sizes": [16],
    "ppo.network.value_hidden_layer_sizes": [16],
}
if TINY:
    VARIANTS = dict(list(VARIANTS.items())[:1])
common = {
    "ppo.num_timesteps": BUDGET, "train.checkpoint_every": BUDGET, "train.seed": SEED,
    "train.final_rollout": False, **(TINY_SETTINGS if TINY else {}),
}
unseen = ["deepmimic_walk"] if TINY else list(UNSEEN)
refs = prepare(OUT / "refs", (["sample"] if TINY else list(TRAIN)) + unseen)
train_refs = [str(refs[n]) for n in (["sample"] if TINY else TRAIN)]
print({k: v for k, v in refs.items()})"""
    ),
    nbf.v4.new_code_cell(
        """# Train every variant (a finished run folder is reused).
runs, wall = {}, {}
for name, overrides in VARIANTS.items():
    run = OUT / "runs" / name.split(" (")[0].replace(" ", "_").replace(".", "")
    if not (run / "policy.msgpack").exists():
        if run.exists():
            import shutil

            shutil.rmtree(run)
        cfg = default_config("improved", "cpu", {**common, **overrides})
        t = time.time()
        train(cfg, train_refs, run, progress=False)
        wall[name] = time.time() - t
    runs[name] = run
    print(f"{name:32s} {run.name:28s} train {wall.get(name, float('nan')):6.0f} s")"""
    ),
    nbf.v4.new_code_cell(
        """# Evaluate each variant on the unseen motions with python -m moim.eval (PD replay beside).
results = {}
for name, run in runs.items():
    out = OUT / "eval" / run.name
    args = ["--run", str(run), "--reference", *[str(refs[n]) for n in unseen],
            "--baselines", "replay", "--no-video", "--out", str(out)]
    if (out / "metrics.json").exists():
        import shutil

        shutil.rmtree(out)
    assert eval_cli.main(args) == 0
    results[name] = json.loads((out / "metrics.json").read_text())

def row(m):
    return (100 * m["delta_end_eff_m"], 100 * m["delta_mpjpe_m"], 100 * m["max_ee_error_m"])

first = next(iter(results.values()))
table = {"PD replay (no policy)": row(first["controllers"]["pd_replay"]["overall"])}
table.update({n: row(r["controllers"]["policy"]["overall"]) for n, r in results.items()})
print(f"unseen motions: {', '.join(unseen)}; budget {BUDGET:,} env steps, seed {SEED}")
print("| variant | ee error [cm] | MPJPE [cm] | max ee error [cm] |")
print("|---|---|---|---|")
for n, (ee, mp, mx) in table.items():
    print(f"| {n} | {ee:.2f} | {mp:.2f} | {mx:.2f} |")"""
    ),
    nbf.v4.new_code_cell(
        """# Per-motion end-effector error of each variant.
names = list(table)
fig, ax = plt.subplots(figsize=(9, 4))
width = 0.8 / len(names)
for i, n in enumerate(names):
    per = (first["controllers"]["pd_replay"] if n.startswith("PD") else
           results[n]["controllers"]["policy"])["per_reference"]
    vals = [100 * per[m]["delta_end_eff_m"] for m in per]
    ax.bar(np.arange(len(per)) + i * width, vals, width, label=n)
ax.set_xticks(np.arange(len(per)) + 0.4 - width / 2, list(per), rotation=20)
ax.set_ylabel("mean end-effector error [cm]")
ax.set_title("Reward ablations on unseen motions")
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "reward_ablations.png", dpi=120)
plt.show()"""
    ),
    nbf.v4.new_markdown_cell(
        """**Answer.** See the table above and `experiments/README.md`, which records the numbers
of the committed run."""
    ),
]
nb = nbf.v4.new_notebook(cells=cells)
nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
nbf.write(nb, HERE / "reward_ablations.ipynb")
print("wrote", HERE / "reward_ablations.ipynb")
