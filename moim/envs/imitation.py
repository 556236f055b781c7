"""ImitationEnv: an iiwa tracks reference motions in MuJoCo MJX (pure JAX, Brax ``Env``).

``reset(rng) -> State`` samples a clip and a start frame and puts the robot on the reference
there; ``step(state, action) -> State`` turns the policy action (in [-1, 1]) into servo
targets, runs ``substeps`` physics steps and scores the robot against one reference frame.
Everything per-episode is in ``State.info``: ``rng``, ``clip``, ``frame`` (the next frame to
be scored), ``target`` (smoothed servo targets [rad]), ``last_action``, ``prev_q`` and
``prev_q_ref`` (for per-step velocities), ``success_count``, ``step_count`` and the
randomised ``kp_scale``/``kv_scale``/``mass_scale``.

Frame timing: the study's code scores the robot against the frame it showed before the
action and then advances (``obs.kind=study``: the first scored frame is the start frame);
the improved env scores against the next frame, the one the action was asked to reach.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from ml_collections import ConfigDict
from mujoco import mjx

from moim.envs import rewards as rw
from moim.envs.config import REWARD_TERMS, control_dt, validate
from moim.envs.observation import improved_observation, study_observation
from moim.envs.randomize import randomized_model, sample_scales
from moim.envs.reference_bank import ReferenceBank, build_bank
from moim.motion.reference import ReferenceMotion
from moim.robots import get_robot
from moim.robots.registry import SITE_ROLES


class ImitationEnv(Env):
    """Reference tracking for one robot; see the module docstring. Positions [m], base frame."""

    def __init__(
        self,
        config: ConfigDict,
        references: Sequence[ReferenceMotion],
        paths: Sequence[str | None] | None = None,
    ):
        validate(config)
        self.config = config
        self.spec = get_robot(config.robot)
        model = self.spec.load_model("mjx")
        model.opt.timestep = float(config.physics_dt)
        if not config.joint_limits:
            model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
        self.mj_model = model
        self.dt = control_dt(config)
        self.bank: ReferenceBank = imitation_bank(config, references, model, paths)
        self._mx = mjx.put_model(model)
        # MuJoCo ids, resolved once.
        self._qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in self.spec.joints])
        self._dadr = np.array([model.jnt_dofadr[model.joint(j).id] for j in self.spec.joints])
        self._act = np.array([model.actuator(a).id for a in self.spec.actuators])
        self._sites = np.array([model.site(self.spec.sites[r]).id for r in SITE_ROLES])
        self._links = np.array([model.body(b).id for b in self.spec.link_bodies])
        self._nj = self.spec.num_joints
        self._na = int(config.action.num_joints)
        if self._na > self._nj:
            raise ValueError(f"action.num_joints={self._na} > robot joints {self._nj}")
        self._lead = 0 if config.obs.kind == "study" else 1
        self._future = np.asarray(config.obs.future_frames, int)
        # run configs written before the option existed lack it (off)
        self._obs_servo_target = bool(config.obs.get("servo_target", False))
        self._smooth_residual = config.action.get("smoothing_on", "target") == "residual"
        self._jw = jnp.asarray(config.reward.joint_weights, jnp.float32)
        self._scales = {
            k: float(config.reward.scales.get(k, 0.0)) for k in REWARD_TERMS[config.reward.kind]
        }
        # run configs written before a term existed lack its sigma (their scale is 0)
        self._sigmas = {k: 1.0 for k in self._scales} | dict(config.reward.get("sigmas", {}))
        self.torque_limit = np.abs(model.actuator_forcerange[self._act]).max(axis=1)
        self._obs_size = int(jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs.shape[-1])

    # --- Brax Env interface -------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self._na

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def reward_names(self) -> tuple[str, ...]:
        return tuple(self._scales)

    def reset(self, rng: jax.Array) -> State:
        """A new episode: random clip, random start frame (``reference.random_start``)."""
        rng, k_clip, k_start, k_rest = jax.random.split(rng, 4)
        clip = jax.random.randint(k_clip, (), 0, self.bank.num_clips)
        length = self.bank.lengths[clip]
        last_start = jnp.maximum(length - int(self.config.reference.min_remaining_frames), 0)
        start = jnp.where(
            self.config.reference.random_start,
            jax.random.randint(k_start, (), 0, last_start + 1),
            0,
        )
        return self.reset_at(clip, start, k_rest, rng_out=rng)

    def reset_at(
        self,
        clip: jax.Array | int,
        start: jax.Array | int,
        rng: jax.Array,
        noise: bool = True,
        rng_out: jax.Array | None = None,
    ) -> State:
        """An episode on clip ``clip`` from frame ``start``: robot on the reference there
        (+ ``reference.init_noise_q`` when ``noise``), reference joint velocities."""
        clip, start = jnp.asarray(clip, jnp.int32), jnp.asarray(start, jnp.int32)
        k_noise, k_rand = jax.random.split(rng)
        row = self.bank.row(clip, start)
        q_ref, dq_ref = self.bank.qpos[row], self.bank.qvel[row]
        amp = float(self.config.reference.init_noise_q) if noise else 0.0
        q0 = q_ref + amp * jax.random.uniform(k_noise, q_ref.shape, minval=-1.0, maxval=1.0)
        data = mjx.make_data(self._mx)
        qpos = data.qpos.at[self._qadr].set(q0)
        qvel = data.qvel.at[self._dadr].set(dq_ref)
        ctrl = data.ctrl.at[self._act].set(q_ref)
        data = mjx.forward(self._mx, data.replace(qpos=qpos, qvel=qvel, ctrl=ctrl))
        info: dict[str, Any] = {
            "rng": rng if rng_out is None else rng_out,
            "clip": clip,
            "frame": start + self._lead,
            "target": q_ref,
            "last_action": jnp.zeros(self._na),
            "prev_q": q0,
            "prev_q_ref": q_ref,
            "success_count": jnp.zeros((), jnp.int32),
            "step_count": jnp.zeros((), jnp.int32),
            **sample_scales(k_rand, self.config.randomize, self._mx),
        }
        zeros = jnp.zeros(self._nj)
        obs = self._observation(data, info, clip, start, zeros, zeros)
        zero = jnp.zeros(())
        metrics = {f"reward/{n}": zero for n in self._scales}
        metrics.update(ee_error_m=zero, elbow_error_m=zero, joint_error_rad=zero, success=zero)
        return State(data, obs, zero, zero, metrics, info)

    def step(self, state: State, action: jax.Array) -> State:
        cfg, info = self.config, dict(state.info)
        clip, length = info["clip"], self.bank.lengths[info["clip"]]
        k = jnp.minimum(info["frame"], length - 1)  # the frame this step is scored against
        row = self.bank.row(clip, k)
        q_ref = self.bank.qpos[row]
        action = jnp.clip(action, -1.0, 1.0)
        target = self._servo_target(action, q_ref)
        s = cfg.action.smoothing
        prev = info["target"]
        if self._smooth_residual:
            # low-pass the residual alone: blend with the last target moved along by the
            # reference's step, so that the reference passes unfiltered
            prev = prev + q_ref - info["prev_q_ref"]
        smoothed = (
            jnp.where(info["step_count"] == 0, target, s * target + (1.0 - s) * prev)
            if s < 1.0
            else target
        )
        ctrl_target = info["target"] if cfg.action.latency_steps else smoothed
        model = randomized_model(self._mx, info, cfg.randomize)
        data = state.pipeline_state.replace(
            ctrl=state.pipeline_state.ctrl.at[self._act].set(ctrl_target)
        )
        data = jax.lax.fori_loop(0, int(cfg.substeps), lambda _, d: mjx.step(model, d), data)

        q, dq = data.qpos[self._qadr], data.qvel[self._dadr]
        sites = data.site_xpos[self._sites]
        ref_sites = self.bank.site_pos[row]
        q_err, dq_err = q_ref - q, self.bank.qvel[row] - dq
        # joint accelerations over the control step (the previous step's end velocities)
        ddq_ref = (self.bank.qvel[row] - self.bank.qvel[self.bank.row(clip, k - 1)]) / self.dt
        ddq = (dq - state.pipeline_state.qvel[self._dadr]) / self.dt
        ee_err, link_err = ref_sites[3] - sites[3], ref_sites[1:3] - sites[1:3]
        step_vel_ref, step_vel = q_ref - info["prev_q_ref"], q - info["prev_q"]
        step_vel_err = step_vel_ref - step_vel
        na = self._na
        if cfg.reward.kind == "study":
            terms = rw.study_terms(q_err[:na], step_vel_err[:na], ee_err, self._jw)
        else:
            terms = rw.improved_terms(
                q_err[:na],
                dq_err[:na],
                ee_err,
                link_err,
                action - info["last_action"],
                ddq_ref[:na] - ddq[:na],
                self._jw,
                self._sigmas,
            )
        weighted = {n: self._scales[n] * terms[n] for n in self._scales}
        reward = sum(weighted.values(), jnp.zeros(()))

        success = jnp.sum(jnp.abs(q_err[:na])) < cfg.termination.success_threshold_rad
        success_count = info["success_count"] + success.astype(jnp.int32)
        ee_dist = jnp.linalg.norm(ee_err)
        done = k >= length - 1  # the clip is over
        term = cfg.termination
        if term.enabled:
            done |= success_count >= term.success_fraction * length
            if term.ee_error_m > 0:
                done |= ee_dist > term.ee_error_m
            if term.joint_error_rad > 0:
                done |= jnp.max(jnp.abs(q_err)) > term.joint_error_rad
        info.update(
            frame=k + 1,
            target=smoothed,
            last_action=action,
            prev_q=q,
            prev_q_ref=q_ref,
            success_count=success_count,
            step_count=info["step_count"] + 1,
        )
        obs = self._observation(data, info, clip, k, step_vel_ref, step_vel)
        metrics = dict(state.metrics)  # keep keys wrappers added (EvalWrapper's "reward")
        metrics.update({f"reward/{n}": v for n, v in weighted.items()})
        metrics.update(
            ee_error_m=ee_dist,
            elbow_error_m=jnp.linalg.norm(link_err[0]),
            joint_error_rad=jnp.mean(jnp.abs(q_err[:na])),
            success=success.astype(jnp.float32),
        )
        return state.replace(
            pipeline_state=data,
            obs=obs,
            reward=reward,
            done=done.astype(jnp.float32),
            metrics=metrics,
            info=info,
        )

    # --- pieces ---------------------------------------------------------------------------
    def _servo_target(self, action: jax.Array, q_ref: jax.Array) -> jax.Array:
        """Servo targets (J,) [rad]: joints beyond ``action.num_joints`` track q_ref."""
        scaled = self.config.action.scale * action
        if self.config.action.kind == "residual":
            scaled = q_ref[: self._na] + scaled
        return q_ref.at[: self._na].set(scaled)

    def _observation(
        self,
        data: mjx.Data,
        info: dict,
        clip: jax.Array,
        k: jax.Array,
        step_vel_ref: jax.Array,
        step_vel: jax.Array,
    ) -> jax.Array:
        """Observation after frame ``k`` was shown/scored (see the obs module); the per-step
        velocities [rad per step] are the study's."""
        q, dq = data.qpos[self._qadr], data.qvel[self._dadr]
        row = self.bank.row(clip, k)
        sites, ref_sites = data.site_xpos[self._sites], self.bank.site_pos[row]
        na = self._na
        if self.config.obs.kind == "study":
            return study_observation(
                self.bank.qpos[row][:na],
                q[:na],
                step_vel_ref[:na],
                step_vel[:na],
                ref_sites[3],
                sites[3],
                self.config.obs.study_normalise,
            )
        # frames past the clip's end read its last frame (ReferenceBank.row)
        return improved_observation(
            q,
            dq,
            self.bank.qpos[self.bank.row(clip, k + self._future)],
            self.bank.qvel[self.bank.row(clip, k + 1)],
            ref_sites[3] - sites[3],
            ref_sites[1] - sites[1],
            info["last_action"],
            info["target"] if self._obs_servo_target else None,
        )

    # --- what rollouts need -----------------------------------------------------------------
    def robot_state(self, data: mjx.Data) -> dict[str, jax.Array]:
        """qpos, qvel (J,), torque (J,) [N m], site_pos (4, 3), link_pos (L, 3) [m].

        Positions are the forward kinematics of the recorded ``qpos``: after ``mjx.step`` the
        data's ``site_xpos`` and ``xpos`` are those of the last physics step's start, one
        substep behind ``qpos`` (the env's reward and observation read those, consistently in
        training and in ``moim.deploy``)."""
        fresh = mjx.kinematics(self._mx, data)
        return {
            "qpos": data.qpos[self._qadr],
            "qvel": data.qvel[self._dadr],
            "torque": data.actuator_force[self._act],
            "site_pos": fresh.site_xpos[self._sites],
            "link_pos": fresh.xpos[self._links],
        }


def imitation_bank(
    config: ConfigDict,
    references: Sequence[ReferenceMotion],
    model: mujoco.MjModel,
    paths: Sequence[str | None] | None = None,
) -> ReferenceBank:
    """The env's reference bank for env config ``config``: its robot, control period,
    resampling and offset augmentation (``reference.*``), kinematics from ``model``."""
    return build_bank(
        references,
        get_robot(config.robot),
        model,
        control_dt(config),
        resample_dt=bool(config.reference.resample),
        paths=paths,
        augment_copies=int(config.reference.get("augment_copies", 0)),
        augment_offset_rad=float(config.reference.get("augment_offset_rad", 0.0)),
    )


def make_env(
    config: ConfigDict,
    references: Sequence[ReferenceMotion | str],
) -> ImitationEnv:
    """Build the env from a config and references (objects or ``.npz`` paths)."""
    spec_name = str(config.robot)
    refs, paths = [], []
    for r in references:
        if isinstance(r, ReferenceMotion):
            refs.append(r)
            paths.append(None)
        else:
            refs.append(ReferenceMotion.load(r, robot=spec_name))
            paths.append(str(r))
    return ImitationEnv(config, refs, paths)


def mujoco_model(env: ImitationEnv) -> mujoco.MjModel:
    """The MuJoCo C model the env simulates (timestep = physics_dt)."""
    return env.mj_model
