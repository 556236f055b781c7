"""GraspEnv: the iiwa + gripper tracks a reference and picks up the object placed where the
demonstrated hand closed (MuJoCo MJX, pure JAX, Brax ``Env``).

Per clip (host side, at construction): the grasp preparation of :mod:`moim.grasp.prepare`
(config ``prepare``: dwell at the grasp, gripper pointing down; its gripper command becomes
the clip's hand state), then grasp/release frames and positions by the rule of
:func:`moim.grasp.scene.grasp_frames`, and the reference hand state ``closed`` (T,).
Per episode (``State.info``): ``rng``, ``clip``, ``frame`` (next frame scored),
``last_action``, object ``obj_size`` (3,) MJCF size, ``obj_mass``, ``obj_friction``,
``table_z``, ``rest_z`` [m], ``was_grasped`` and ``step_count``.

Reward terms (each weighted by ``reward.scales[name]``, logged as ``reward/<name>``):

* ``joint_pos``  exp(-|q_ref - q|^2 / s^2), the 7 arm joints [rad].
* ``ee_pos``     exp(-|x_ee_ref - x_ee|^2 / s^2), flange site [m].
* ``approach``   exp(-|x_obj - x_grasp|^2 / s^2) up to the grasp frame (object centre to
  grasp site) [m].
* ``grasp``      1 while both fingers touch the object and the reference hand is closed.
* ``hold``       1 while grasped (both fingers + off the table) and the hand is closed.
* ``place``      exp(-|x_obj - x_place|^2 / s^2) from the release frame on [m].

Episodes start ``reference.min_lead_frames``..``max_lead_frames`` control steps before the
clip's grasp frame (evaluation: ``eval_lead_frames``). The object's yaw turns its y edge (the
held width) to the fingers' closing axis at the grasp frame, +- ``object.yaw_noise_rad``.
The gripper follows the reference hand state (``action.gripper=reference``, the default) or
an 8th action (``policy``).

Termination: clip end; drop (grasped before, the reference hand still closed, object more
than ``termination.drop_distance_m`` from the grasp site); flange error above
``termination.ee_error_m``; diverged physics (non-finite state, observation or reward: the
step then returns reward 0 and a zero observation, ``metrics["diverged"]`` = 1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from ml_collections import ConfigDict
from mujoco import mjx

from moim.envs.reference_bank import build_bank
from moim.envs.rewards import kernel
from moim.errors import InputError
from moim.grasp.assets import COMPATIBLE_ROBOTS, gripper_assets
from moim.grasp.config import REWARD_TERMS, nominal_object, prepare_params, validate
from moim.grasp.detection import GraspIds, grasp_state_mjx
from moim.grasp.prepare import prepare
from moim.grasp.scene import build_scene, grasp_frames, grasp_site_path, grasp_yaw
from moim.motion.reference import ReferenceMotion
from moim.robots import get_robot


class GraspEnv(Env):
    """Imitate-and-grasp; see the module docstring. Positions [m] in the base frame."""

    def __init__(self, config: ConfigDict, references: Sequence[ReferenceMotion]):
        validate(config)
        self.config = config
        self.assets = a = gripper_assets(config.robot)
        self.spec = spec = get_robot(config.robot)
        self.obj0 = obj0 = nominal_object(config)
        model = build_scene(obj0, mjx=True, timestep=float(config.physics_dt), assets=a)
        model.opt.iterations = int(config.solver.iterations)
        model.opt.ls_iterations = int(config.solver.ls_iterations)
        self.mj_model = model
        self.dt = float(config.substeps) * float(config.physics_dt)
        refs = [self._as_gripper_ref(r) for r in references]
        self.bank = build_bank(
            refs, spec, model, self.dt, resample_dt=bool(config.reference.resample)
        )
        self._placements(refs)
        self._mx = mjx.put_model(model)
        # ids, resolved once
        self._qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in spec.joints])
        self._dadr = np.array([model.jnt_dofadr[model.joint(j).id] for j in spec.joints])
        self._fadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in a.finger_joints])
        self._act = np.array([model.actuator(n).id for n in spec.actuators])
        self._grip = model.actuator(a.actuator).id
        self._ee = model.site(spec.sites["ee"]).id
        self._site = model.site(a.grasp_site).id
        self._ids = GraspIds.from_model(model, a)
        self._obj_qadr = int(model.jnt_qposadr[model.joint(a.object_joint).id])
        self._obj_geom = self._ids.obj
        self._table_geom = self._ids.table
        self._obj_pairs = np.array(
            [
                i
                for i in range(model.npair)
                if self._obj_geom in (model.pair_geom1[i], model.pair_geom2[i])
            ]
        )
        self._future = np.asarray(config.obs.future_frames, int)
        self._na = 7 + (1 if config.action.gripper == "policy" else 0)
        self._scales = {k: float(config.reward.scales.get(k, 0.0)) for k in REWARD_TERMS}
        self._obs_size = int(jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs.shape[-1])

    # --- construction helpers ------------------------------------------------------------
    def _as_gripper_ref(self, ref: ReferenceMotion) -> ReferenceMotion:
        if ref.robot not in COMPATIBLE_ROBOTS:
            raise InputError(
                ref.source or None,
                f"reference is for robot {ref.robot!r}; the "
                f"grasp env takes {', '.join(COMPATIBLE_ROBOTS)}",
            )
        ref = replace(ref, robot=self.spec.name)
        params = prepare_params(self.config)
        if params is None:
            return ref
        return prepare(
            ref,
            params,
            min_reach_x=float(self.config.reference.min_reach_x),
            assets=self.assets,
        ).reference

    def _placements(self, refs: Sequence[ReferenceMotion]) -> None:
        """Per-clip grasp/release frames, positions and hand state at the control dt."""
        t_max = self.bank.max_length
        g, r, gp, pp, closed, yaw = [], [], [], [], [], []
        for c, ref in enumerate(refs):
            n = int(self.bank.lengths[c])
            q = np.asarray(self.bank.qpos[self.bank.clip_rows(c)], float)
            hand = ref.hand_closed
            if hand is not None and len(hand) != n:  # resampled: nearest row in time
                idx = np.clip(
                    np.round(np.arange(n) * self.dt / ref.dt).astype(int), 0, len(hand) - 1
                )
                hand = np.asarray(hand)[idx]
            rs = replace(
                ref,
                qpos=q,
                qvel=None,
                site_pos=np.zeros((n, len(ref.site_names), 3)),
                human_points=np.zeros((n, 4, 3)),
                source_time=None,
                dt=self.dt,
                hand_closed=hand,
            )
            p = grasp_frames(
                rs,
                min_reach_x=float(self.config.reference.min_reach_x),
                site_path=grasp_site_path(q, self.assets),
            )
            g.append(p.grasp_frame)
            yaw.append(grasp_yaw(q[p.grasp_frame], self.assets))
            r.append(p.release_frame)
            gp.append(p.grasp_pos)
            pp.append(p.place_pos)
            closed.append(np.concatenate([p.closed, np.repeat(p.closed[-1:], t_max - n)]))
        f32 = jnp.float32
        self.grasp_frame = jnp.asarray(g, jnp.int32)
        self.release_frame = jnp.asarray(r, jnp.int32)
        self.grasp_pos = jnp.asarray(np.stack(gp), f32)
        self.place_pos = jnp.asarray(np.stack(pp), f32)
        self.closed = jnp.asarray(np.stack(closed), f32)
        self.grasp_yaw = jnp.asarray(yaw, f32)  # object yaw that faces the fingers [rad]

    # --- Brax Env interface ----------------------------------------------------------------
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
        rng, k_clip = jax.random.split(rng)
        return self.reset_at(rng, jax.random.randint(k_clip, (), 0, self.bank.num_clips))

    def reset_at(self, rng: jax.Array, clip: jax.Array) -> State:
        """An episode on clip ``clip`` (start frame and object from ``rng``)."""
        rng, k_start, k_obj = jax.random.split(rng, 3)
        clip = jnp.asarray(clip, jnp.int32)
        start = self._start_frame(k_start, clip)
        obj = self._sample_object(k_obj, clip)
        row = self.bank.row(clip, start)
        q_ref = self.bank.qpos[row]
        data = mjx.make_data(self._mx)
        qpos = data.qpos.at[self._qadr].set(q_ref).at[self._fadr].set(self.assets.ctrl_open)
        qpos = qpos.at[self._obj_qadr : self._obj_qadr + 3].set(obj["obj_pos"])
        half = 0.5 * obj["obj_yaw"]
        quat = jnp.stack([jnp.cos(half), 0.0 * half, 0.0 * half, jnp.sin(half)])
        qpos = qpos.at[self._obj_qadr + 3 : self._obj_qadr + 7].set(quat)
        qvel = data.qvel.at[self._dadr].set(self.bank.qvel[row])
        ctrl = data.ctrl.at[self._act].set(q_ref).at[self._grip].set(self.assets.ctrl_open)
        model = self._episode_model(obj)
        data = mjx.forward(model, data.replace(qpos=qpos, qvel=qvel, ctrl=ctrl))
        info: dict[str, Any] = {
            "rng": rng,
            "clip": clip,
            "frame": start + 1,
            "last_action": jnp.zeros(self._na),
            "was_grasped": jnp.zeros((), bool),
            "step_count": jnp.zeros((), jnp.int32),
            **{k: v for k, v in obj.items() if k not in ("obj_pos", "obj_yaw")},
        }
        obs = self._observation(data, info, clip, start)
        zero = jnp.zeros(())
        metrics = {f"reward/{n}": zero for n in self._scales}
        metrics.update(
            ee_error_m=zero,
            grasped=zero,
            dropped=zero,
            object_lift_m=zero,
            place_error_m=zero,
            diverged=zero,
        )
        return State(data, obs, zero, zero, metrics, info)

    def step(self, state: State, action: jax.Array) -> State:
        cfg, info = self.config, dict(state.info)
        clip = info["clip"]
        length = self.bank.lengths[clip]
        k = jnp.minimum(info["frame"], length - 1)
        row = self.bank.row(clip, k)
        q_ref = self.bank.qpos[row]
        closed_ref = self.closed[clip, k]
        action = jnp.clip(action, -1.0, 1.0)
        target = q_ref + cfg.action.scale * action[:7]
        a = self.assets
        if cfg.action.gripper == "policy":
            squeeze = 0.5 * (action[7] + 1.0)
        else:
            squeeze = closed_ref
        grip = a.ctrl_open + squeeze * (a.ctrl_closed - a.ctrl_open)
        ctrl = state.pipeline_state.ctrl.at[self._act].set(target).at[self._grip].set(grip)
        model = self._episode_model(info)
        data = state.pipeline_state.replace(ctrl=ctrl)
        data = jax.lax.fori_loop(0, int(cfg.substeps), lambda _, d: mjx.step(model, d), data)

        q = data.qpos[self._qadr]
        ee_err = self.bank.site_pos[row, 3] - data.site_xpos[self._ee]
        obj_pos = data.xpos[self._ids.obj_body]
        site = data.site_xpos[self._site]
        d_obj = jnp.linalg.norm(obj_pos - site)
        gs = grasp_state_mjx(data, self._ids, info["rest_z"])
        both = gs["left"] & gs["right"]
        sig = cfg.reward.sigmas
        terms = {
            "joint_pos": kernel(jnp.sum((q_ref - q) ** 2), sig.joint_pos),
            "ee_pos": kernel(jnp.sum(ee_err**2), sig.ee_pos),
            "approach": kernel(d_obj**2, sig.approach) * (k <= self.grasp_frame[clip]),
            "grasp": (both * closed_ref).astype(jnp.float32),
            "hold": (gs["grasped"] * closed_ref).astype(jnp.float32),
            "place": kernel(jnp.sum((obj_pos - self.place_pos[clip]) ** 2), sig.place)
            * (k >= self.release_frame[clip]),
        }
        weighted = {n: self._scales[n] * terms[n] for n in self._scales}
        reward = sum(weighted.values(), jnp.zeros(()))
        was = info["was_grasped"] | gs["grasped"]
        dropped = was & (closed_ref > 0.5) & (d_obj > cfg.termination.drop_distance_m)
        ee_dist = jnp.linalg.norm(ee_err)
        done = (k >= length - 1) | dropped
        if cfg.termination.ee_error_m > 0:
            done |= ee_dist > cfg.termination.ee_error_m
        info.update(
            frame=k + 1, last_action=action, was_grasped=was, step_count=info["step_count"] + 1
        )
        obs = self._observation(data, info, clip, k)
        metrics = dict(state.metrics)  # keep keys wrappers added (EvalWrapper's "reward")
        new = {f"reward/{n}": v for n, v in weighted.items()}
        new.update(
            ee_error_m=ee_dist,
            grasped=gs["grasped"].astype(jnp.float32),
            dropped=dropped.astype(jnp.float32),
            object_lift_m=obj_pos[2] - info["rest_z"],
            place_error_m=jnp.linalg.norm(obj_pos - self.place_pos[clip]),
        )
        # diverged physics (a contact blow-up gives NaN/inf): end the episode with zero
        # reward and a zero observation, so no NaN reaches PPO's batch or the normaliser
        # (the auto-reset then replaces the state); counted in metrics["diverged"]
        ok = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        ok &= jnp.all(jnp.isfinite(obs)) & jnp.isfinite(reward)
        done |= ~ok
        metrics.update({n: jnp.where(ok, v, 0.0) for n, v in new.items()})
        metrics["diverged"] = (~ok).astype(jnp.float32)
        return state.replace(
            pipeline_state=data,
            obs=jnp.where(ok, obs, 0.0),
            reward=jnp.where(ok, reward, 0.0),
            done=done.astype(jnp.float32),
            metrics=metrics,
            info=info,
        )

    # --- pieces ---------------------------------------------------------------------------
    def _start_frame(self, rng: jax.Array, clip: jax.Array) -> jax.Array:
        """Training: uniform in [g - max_lead, g - min_lead] (max_lead 0: from frame 0);
        evaluation (``random_start`` false): g - eval_lead; g = the clip's grasp frame,
        clamped to the clip."""
        r = self.config.reference
        g = self.grasp_frame[clip]
        if not r.random_start:
            return jnp.maximum(g - int(r.get("eval_lead_frames", 0)), 0)
        hi = jnp.maximum(g - int(r.min_lead_frames), 0)
        max_lead = int(r.get("max_lead_frames", 0))
        lo = jnp.maximum(g - max_lead, 0) if max_lead else jnp.zeros((), jnp.int32)
        return jax.random.randint(rng, (), lo, hi + 1)

    def _sample_object(self, rng: jax.Array, clip: jax.Array) -> dict[str, jax.Array]:
        """Object size (3,) (MJCF semantics), mass, friction, centre and table height."""
        o = self.config.object
        size0 = jnp.asarray(self.obj0.mjcf_size, jnp.float32)
        k1, k2, k3, k4 = jax.random.split(rng, 4)
        if o.randomize:
            size = size0 * jax.random.uniform(
                k1, (3,), minval=o.size_scale[0], maxval=o.size_scale[1]
            )
            mass = jax.random.uniform(k2, (), minval=o.mass_range[0], maxval=o.mass_range[1])
            fric = jax.random.uniform(
                k3, (), minval=o.friction_range[0], maxval=o.friction_range[1]
            )
            off = jax.random.uniform(k4, (2,), minval=-o.offset_xy, maxval=o.offset_xy)
            k5 = jax.random.fold_in(k4, 1)
            yaw_noise = float(o.get("yaw_noise_rad", 0.0))
            d_yaw = jax.random.uniform(k5, (), minval=-yaw_noise, maxval=yaw_noise)
        else:
            size, mass, fric, off = size0, jnp.asarray(o.mass), jnp.asarray(o.friction), 0.0
            d_yaw = jnp.zeros(())
        half_z = size[2] if self.obj0.shape == "box" else size[1]
        centre = self.grasp_pos[clip].at[:2].add(off)
        table_z = centre[2] - half_z
        return {
            "obj_size": size,
            "obj_mass": jnp.asarray(mass, jnp.float32),
            "obj_friction": jnp.asarray(fric, jnp.float32),
            "table_z": table_z,
            "rest_z": centre[2],
            "obj_pos": centre,
            "obj_yaw": self.grasp_yaw[clip] + d_yaw,
        }

    def _episode_model(self, info: dict) -> mjx.Model:
        """The MJX model with this episode's object and table height."""
        m = self._mx
        size, mass = info["obj_size"], info["obj_mass"]
        if self.obj0.shape == "box":
            a, b, c = size[0], size[1], size[2]
            inertia = mass / 3 * jnp.stack([b * b + c * c, a * a + c * c, a * a + b * b])
        else:
            r, hz = size[0], size[1]
            side = mass * (3 * r * r + 4 * hz * hz) / 12
            inertia = jnp.stack([side, side, mass * r * r / 2])
        body = self._ids.obj_body
        fr = m.pair_friction.at[self._obj_pairs, :2].set(info["obj_friction"])
        return m.replace(
            geom_size=m.geom_size.at[self._obj_geom].set(size),
            geom_pos=m.geom_pos.at[self._table_geom, 2].set(info["table_z"]),
            body_mass=m.body_mass.at[body].set(mass),
            body_inertia=m.body_inertia.at[body].set(inertia),
            pair_friction=fr,
        )

    def _observation(self, data: mjx.Data, info: dict, clip: jax.Array, k: jax.Array) -> jax.Array:
        """[q, dq (7), finger opening (1), q_ref(k+f) - q (F x 7), dq_ref (7), ee error (3),
        object - grasp site (3), place target - object (3), object quat (4), finger contacts
        (2), reference hand state at k+f (F), last action (A)]."""
        last = self.bank.lengths[clip] - 1
        fut = jnp.minimum(k + self._future, last)
        q, dq = data.qpos[self._qadr], data.qvel[self._dadr]
        obj = data.xpos[self._ids.obj_body]
        gs = grasp_state_mjx(data, self._ids, info["rest_z"])
        return jnp.concatenate(
            [
                q,
                dq,
                jnp.mean(data.qpos[self._fadr])[None],
                (self.bank.qpos[self.bank.row(clip, fut)] - q).ravel(),
                self.bank.qvel[self.bank.row(clip, k + 1)],
                self.bank.site_pos[self.bank.row(clip, k), 3] - data.site_xpos[self._ee],
                obj - data.site_xpos[self._site],
                self.place_pos[clip] - obj,
                data.xquat[self._ids.obj_body],
                jnp.stack([gs["left"], gs["right"]]).astype(jnp.float32),
                self.closed[clip, fut],
                info["last_action"],
            ]
        )


def make_env(config: ConfigDict, references: Sequence[ReferenceMotion | str]) -> GraspEnv:
    """Build the env from a config and references (objects or ``.npz`` paths)."""
    refs = [r if isinstance(r, ReferenceMotion) else ReferenceMotion.load(r) for r in references]
    return GraspEnv(config, refs)
