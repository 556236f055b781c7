"""The evaluation's rollouts in another simulator (``python -m moim.eval --sim ...``).

Each policy (the one under test and a ``study_run`` baseline) is exported
(:func:`moim.export.policy.export_policy`, unless the folder already is an export) and played
through :class:`moim.deploy.Controller`; PD replay runs through the same controller with the
reference as its targets, in the same simulator. References are checked and, with
``resample``, resampled to each policy's control period as in the MJX evaluation, and their
site and link positions come from the same forward kinematics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ml_collections import ConfigDict

from moim.errors import ConfigError
from moim.motion.reference import ReferenceMotion
from moim.motion.rollout import Rollout
from moim.sim.config import default_config


def exported(run: Path, out: Path) -> Path:
    """``run`` itself when it is an exported policy folder, else its export into ``out``."""
    from moim.export.policy import export_policy

    if (run / "policy.onnx").is_file():
        return run
    return export_policy(run, out)


def sim_rollouts(
    sim_name: str,
    runs: dict[str, Path],
    refs: Sequence[ReferenceMotion],
    ref_paths: Sequence[Path],
    names: Sequence[str],
    cfg: ConfigDict,
    export_dir: Path,
    resample: bool,
    replay: str | None = "policy",
) -> tuple[dict[str, dict[str, Rollout]], dict[str, Any]]:
    """``{controller: {reference: Rollout}}`` in ``sim_name`` for the policy folders ``runs``
    (controller -> folder) and, when ``replay`` names one of them, PD replay under that
    policy's controller settings (control period, smoothing); plus what was run."""
    from moim.deploy import Controller, load_policy
    from moim.envs.reference_bank import check_reference, forward_kinematics
    from moim.eval.report import PD_REPLAY
    from moim.robots import get_robot
    from moim.sim.rollout import gain_factors, sim_rollout, simulator_factory

    make_sim = simulator_factory(sim_name)
    out: dict[str, dict[str, Rollout]] = {}
    info: dict[str, Any] = {"sim": sim_name, "deploy": cfg.to_dict(), "policies": {}}
    plays = [(c, c, False) for c in runs]
    if replay is not None:
        plays.append((PD_REPLAY, replay, True))
    policies = {}
    for c, folder in runs.items():
        path = exported(folder, export_dir / c)
        policies[c] = load_policy(path)
        info["policies"][c] = {"onnx": "exported" if path != folder else str(path)}
    for controller, source, is_replay in plays:
        policy = policies[source]
        spec = get_robot(policy.meta["robot"])
        kp, kv = gain_factors(spec, cfg)
        model = spec.load_model("robot")

        def kinematics(q, model=model, spec=spec):
            return forward_kinematics(model, spec, q)

        extra = {"servo": str(cfg.pybullet_servo)} if sim_name == "pybullet" else {}
        sim = make_sim(spec, cfg.physics_dt, kp, kv, **extra)
        try:
            per: dict[str, Rollout] = {}
            for ref, path, name in zip(refs, ref_paths, names, strict=True):
                q, dq = check_reference(
                    ref, spec, policy.control_period, resample_dt=resample, path=path
                )
                sites, links = kinematics(q)
                ctrl = Controller(policy, q, dq, replay=is_replay)
                meta = {"controller": controller, "reference_name": name, "reference": str(path)}
                per[name] = sim_rollout(ctrl, sim, cfg, sites, links, kinematics, meta)
            out[controller] = per
        finally:
            sim.close()
    return out, info


def mjx_overrides(cfg: ConfigDict, control_period: float) -> dict[str, Any]:
    """The deploy settings as env-config overrides for the MJX evaluation: the world's
    latency, 0 or one control period -> ``action.latency_steps`` 0 or 1 (also for a policy
    trained with another); gain factors -> fixed ``randomize`` ranges (``gain_error`` -> a
    uniform range per actuator). Noise and other latencies have no MJX counterpart: a
    ConfigError says which simulator has them."""
    base = default_config()
    for key in ("noise_q_rad", "noise_qd_rad_s", "physics_dt", "pybullet_servo"):
        if cfg[key] != base[key]:
            raise ConfigError(
                f"deploy.{key} has no MJX counterpart; use --sim mujoco or --sim pybullet"
            )
    lat = float(cfg.latency_s)
    if lat > 0 and not math.isclose(lat, control_period, rel_tol=1e-6):
        raise ConfigError(
            f"--sim mjx delays whole control steps: deploy.latency_s must be 0 or "
            f"{control_period:g} s (one step); use --sim mujoco or pybullet for {lat:g} s"
        )
    out: dict[str, Any] = {"action.latency_steps": int(lat > 0)}
    e, kp, kv = float(cfg.gain_error), float(cfg.kp_scale), float(cfg.kv_scale)
    if (e, kp, kv) != (0.0, 1.0, 1.0):
        out["randomize.enabled"] = True
        out["randomize.kp_scale"] = [kp * (1 - e), kp * (1 + e)]
        out["randomize.kv_scale"] = [kv * (1 - e), kv * (1 + e)]
        out["randomize.mass_scale"] = [1.0, 1.0]
    return out
