"""`ArmReach`: reach a random target, with or without obstacles.

The environment wires the task's pieces together (scene sampling in
`scene.py`, observation in `observation.py`, reward terms in `rewards.py`,
the sim-to-real options in `armjax/envs/robust.py`). Kinematics and collision
checks are computed in JAX from qpos, so both physics backends feed the task
the same numbers.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from armjax import geometry, kinematics, physics as physics_lib
from armjax.envs import rng, robust
from armjax.envs.base import Env, PhysicsState, State
from armjax.envs.reach import observation, rewards, track
from armjax.envs.reach.config import TARGET_REGIONS, TASK_KEYS, ReachConfig
from armjax.envs.reach.scene import OBSTACLE_SLOTS, Scene
from armjax.mjcf import load_model

# episode metrics every step reports, besides one "reward/<term>" per term
_METRICS = ("distance", "success", "collision", "episode_end", "episode_return", "episode_length",
            "nan_actions", "physics_resets", "reached", "ee_speed", "collision_table", "collision_obstacle",
            "collision_self", "self_guard")


def check_config(config: ReachConfig, nu: int) -> None:
    """One clear error for a setting the task cannot run with."""
    if config.target_region not in TARGET_REGIONS:
        raise ValueError(f"target_region={config.target_region!r}; choose one of {TARGET_REGIONS}")
    if not 0 <= config.min_obstacles <= config.max_obstacles <= OBSTACLE_SLOTS:
        raise ValueError(f"need 0 <= min_obstacles <= max_obstacles <= {OBSTACLE_SLOTS}, got "
                         f"{config.min_obstacles}, {config.max_obstacles}")
    unknown = set(config.reward_scales) - set(rewards.DEFAULT_REWARD_SCALES)
    if unknown:
        raise ValueError(f"unknown reward terms {sorted(unknown)}; valid: {sorted(rewards.DEFAULT_REWARD_SCALES)}")
    if len(config.velocity_limits) != nu:
        raise ValueError(f"velocity_limits has {len(config.velocity_limits)} entries, model has {nu} actuators")
    if config.action_noise < 0:
        raise ValueError(f"action_noise must be >= 0, got {config.action_noise}")
    if config.history < 1:
        raise ValueError(f"history must be >= 1, got {config.history}")
    if config.target_fine_scale < 0:
        raise ValueError(f"target_fine_scale must be >= 0 (0: off), got {config.target_fine_scale}")


class ArmReach(Env):
    """`arm_reach` and, with obstacles configured, `arm_reach_obstacles`."""

    obstacle_slots = OBSTACLE_SLOTS

    def __init__(self, config: ReachConfig, model: mujoco.MjModel | None = None):
        if model is None:
            model = load_model(config.scene)
        self.config = config
        self.physics = physics_lib.make(config.physics, model, config.ctrl_dt, constraints=config.constraints)
        self.model = self.physics.model
        check_config(config, self.model.nu)
        self.chain = kinematics.chain_from_model(self.model)
        self.scene = Scene(self.model, self.chain, config)
        self.joint_low, self.joint_high = self.scene.lo, self.scene.hi
        self.step_size = jnp.asarray(config.velocity_limits, jnp.float32) * config.ctrl_dt
        self.workspace_radius = float(np.linalg.norm(np.asarray(self.chain.ee_pos(jnp.zeros(self.model.nq)))))
        self.reward_scales = {**{k: 0.0 for k in rewards.DEFAULT_REWARD_SCALES}, **config.reward_scales}
        self.bank = (track.load_bank(config.track_bank, self.model.nq, OBSTACLE_SLOTS, self.has_obstacles)
                     if config.track_bank else None)
        planned = self.bank is not None
        optional = {"proximity": self.has_obstacles, "self_proximity": bool(self.scene.self_pairs),
                    "collision_horizon": True, "hold": True, "arrival_speed": True,
                    "tracking": planned, "progress": planned}
        self._terms = tuple(k for k in rewards.DEFAULT_REWARD_SCALES
                            if k not in optional or (optional[k] and self.reward_scales[k]))
        self.dynamics = robust.Dynamics(self.model, config)
        self._delay = robust.check_delay(config.action_delay)
        self._obs_noise = robust.check_obs_noise(config.obs_noise)
        self._noisy_obs = any(v > 0 for v in self._obs_noise.values())
        self._needs_noise_key = self._noisy_obs or config.action_noise > 0
        sizes = observation.feature_sizes(config, self.model.nu, len(self.chain.capsule_body), OBSTACLE_SLOTS,
                                          len(self.scene.self_pairs))
        self.observation_layout = observation.layout(sizes)
        self.frame_size = sum(sizes.values())

    # ------------------------------------------------------------- interface
    @property
    def action_size(self) -> int:
        return self.model.nu

    @property
    def has_obstacles(self) -> bool:
        return self.config.has_obstacles

    @property
    def observation_size(self) -> int:
        return self.frame_size * self.config.history

    @property
    def episode_length(self) -> int:
        return self.config.episode_length

    def default_task(self) -> dict[str, jax.Array]:
        """The config's task parameters as arrays: what `reset(key, task)` reads."""
        return {k: jnp.asarray(v, jnp.int32 if k.endswith("obstacles") else jnp.float32)
                for k, v in self._task(None).items()}

    def _task(self, task: dict | None) -> dict:
        c = self.config
        if task is None:
            # Python constants: without a curriculum nothing new is traced
            return {"min_obstacles": c.min_obstacles, "max_obstacles": c.max_obstacles, "obstacle_scale": 1.0,
                    "obstacle_path_offset": c.obstacle_path_offset, "target_range": c.target_range,
                    "workspace_scale": c.workspace_scale}
        bad = sorted(set(task) ^ set(TASK_KEYS))
        if bad:
            raise ValueError(f"task parameters {bad} missing or unknown; expected {TASK_KEYS}")
        # a curriculum may ask for fewer obstacles than the slots, never more
        return {**task, "min_obstacles": jnp.clip(task["min_obstacles"], 0, c.max_obstacles),
                "max_obstacles": jnp.clip(task["max_obstacles"], task["min_obstacles"], c.max_obstacles)}

    def clearance(self, qpos: jax.Array, obstacles: dict) -> jax.Array:
        """The arm's smallest distance to any active obstacle (m); inf if none."""
        return jnp.min(self.scene.slot_clearance(self.chain.capsules(qpos), obstacles))

    def collision_margin(self, qpos: jax.Array, obstacles: dict | None) -> jax.Array:
        """The distance (m) by which the arm at `qpos` clears the world (obstacles,
        and the table where it is checked); < 0 is a collision. Its links' distance
        to each other is `self_clearance`: they sit 1.75 cm apart at home, so the
        two take different margins."""
        caps = self.chain.capsules(qpos)
        margin = jnp.asarray(jnp.inf, jnp.float32)
        if self.config.table_collision:
            margin = jnp.minimum(margin, self.scene.table_clearance(caps))
        if self.has_obstacles:
            margin = jnp.minimum(margin, jnp.min(self.scene.slot_clearance(caps, obstacles)))
        return margin

    def self_clearance(self, qpos: jax.Array) -> jax.Array:
        """The smallest distance (m) between two links the allowed-collision
        matrix checks; < 0 is a self-collision, inf when self_collision is off."""
        return self.scene.self_clearance(self.chain.capsules(qpos))

    def commanded(self, ctrl: jax.Array, action: jax.Array) -> jax.Array:
        """The joint position targets after `action` (in [-1, 1]) is applied to targets `ctrl`."""
        return jnp.clip(ctrl + action * self.step_size, self.joint_low, self.joint_high)

    # ------------------------------------------------------------------ reset
    def reset(self, key: jax.Array, task: dict[str, jax.Array] | None = None, scene: jax.Array | None = None) -> State:
        """A fresh episode; `task` (see `default_task`) overrides the config's
        task parameters; `scene`: with a bank (`track_bank`), play that scene
        of it (default: one drawn from `key`)."""
        t = self._task(task)
        key = rng.typed(key)
        k_start, k_target, k_obs, k_next = jax.random.split(key, 4)
        qpos, target, goal_q, obstacles, info = self._draw_scene((k_start, k_target, k_obs), t, scene)
        info.update({
            "rng": rng.raw(k_next),
            "target": target,
            "goal_qpos": goal_q,
            "prev_action": jnp.zeros(self.action_size),
            "step": jnp.zeros((), jnp.int32),
            "episode_return": jnp.zeros(()),
            "settled": jnp.zeros((), jnp.int32),  # steps in a row within the radius, slow enough
        })
        ee = self.chain.ee_pos(qpos)
        info["prev_ee"] = ee
        if self.has_obstacles:
            info["obstacles"] = obstacles
        if task is not None:
            info["task"] = task
        k_noise = self._reset_robust(key, info)
        phys = PhysicsState(qpos=qpos, qvel=jnp.zeros(self.model.nv), ctrl=qpos[: self.model.nu])
        obs, _ = self._observe(phys, info, k_noise)
        if self.config.history > 1:
            info["obs_history"] = jnp.broadcast_to(obs, (self.config.history - 1, obs.shape[0]))
            obs, _ = robust.push_history(info["obs_history"], obs)
        info["final_obs"] = obs
        zero = jnp.zeros(())
        metrics = {**{f"reward/{k}": zero for k in self._terms}, **{k: zero for k in _METRICS}}
        metrics["distance"] = jnp.linalg.norm(ee - target)
        return State(physics=phys, obs=obs, reward=zero, done=zero, truncation=zero, metrics=metrics, info=info)

    def _draw_scene(self, keys: tuple, t: dict, scene: jax.Array | None = None
                    ) -> tuple[jax.Array, jax.Array, jax.Array, dict | None, dict]:
        """(start, target, goal configuration, obstacles or None, the scene's
        own info): drawn, or a planned scene of the bank."""
        k_start, k_target, k_obs = keys
        if self.bank is not None:
            index = jax.random.randint(k_start, (), 0, self.bank.size) if scene is None else scene
            qpos, target, goal_q, obstacles = track.scene(self.bank, index)
            return qpos, target, goal_q, obstacles, {"scene": index, "progress": jnp.zeros(())}
        qpos = self.scene.start(k_start, t)
        target, goal_q = self.scene.target(k_target, t)
        obstacles = None
        if self.has_obstacles:
            obstacles = self.scene.obstacles(k_obs, qpos, goal_q, self.chain.ee_pos(qpos), target, t)
        return qpos, target, goal_q, obstacles, {}

    def _reset_robust(self, key: jax.Array, info: dict) -> jax.Array | None:
        """The episode's sim-to-real draws into `info`; the first noise key.

        They come from keys of their own, so the task itself (start, target,
        obstacles) is the same with or without them."""
        if self.dynamics.enabled:
            info["dynamics"] = self.dynamics.sample(jax.random.fold_in(key, 1))
        if self._delay[1] > 0:
            info["delay"] = jax.random.randint(jax.random.fold_in(key, 2), (), self._delay[0], self._delay[1] + 1)
            info["action_queue"] = jnp.zeros((self._delay[1], self.action_size))
        if not self._needs_noise_key:
            return None
        k_noise, noise_next = jax.random.split(jax.random.fold_in(key, 3))
        info["noise_rng"] = rng.raw(noise_next)
        return k_noise

    # ------------------------------------------------------------ observation
    def _geometry(self, qpos: jax.Array, info: dict) -> dict:
        """The exact geometry the reward and termination use."""
        ee, caps = self.chain.ee_and_capsules(qpos)
        geo = {"ee": ee, "dist": jnp.linalg.norm(info["target"] - ee), "table": self.scene.table_clearance(caps)}
        geo.update(self._self_clearances(caps))
        if self.has_obstacles:
            geo.update(self._obstacle_clearances(caps, info["obstacles"]))
            geo["clearance"] = jnp.min(geo["per_slot"])
        return geo

    def _self_clearances(self, caps: kinematics.Capsules) -> dict:
        if self.config.self_clearance_obs:
            per_pair = self.scene.self_pair_clearance(caps)
            return {"self_pairs": per_pair, "self": per_pair.min()}
        return {"self": self.scene.self_clearance(caps)}

    def _obstacle_clearances(self, caps: kinematics.Capsules, obstacles: dict) -> dict:
        if self.config.link_clearance_obs:
            per_link = self.scene.link_slot_clearance(caps, obstacles)
            return {"per_link": per_link, "per_slot": per_link.min(axis=0)}
        return {"per_slot": self.scene.slot_clearance(caps, obstacles)}

    def _observe(self, phys: PhysicsState, info: dict, noise_key: jax.Array | None = None) -> tuple[jax.Array, dict]:
        """(one observation frame, the true geometry the reward and termination use).

        With observation noise on, the frame is computed from noisy joint
        angles, velocities, target and obstacle positions (so the end-effector
        position it reports is off too); the geometry stays exact.
        """
        geo = self._geometry(phys.qpos, info)
        qpos, qvel, target, obstacles = phys.qpos, phys.qvel, info["target"], info.get("obstacles")
        ee, seen = geo["ee"], geo
        if self._noisy_obs and noise_key is not None:
            qpos, qvel, target, obstacles = robust.noisy_inputs(self._obs_noise, noise_key, qpos, qvel, target,
                                                                obstacles)
            ee, caps = self.chain.ee_and_capsules(qpos)
            seen = self._self_clearances(caps)
            if self.has_obstacles:
                seen.update(self._obstacle_clearances(caps, obstacles))
        mid, half_range = (self.joint_high + self.joint_low) / 2, (self.joint_high - self.joint_low) / 2
        r = self.workspace_radius
        parts = observation.features(self.config, r, mid, half_range, qpos, qvel, ee, target, info["prev_action"])
        if self.has_obstacles:
            parts += observation.obstacle_features(self.config, r, ee, obstacles, seen["per_slot"],
                                                   seen.get("per_link"))
        if self.config.self_clearance_obs:
            parts += observation.self_clearance_features(self.config, seen["self_pairs"])
        if self.bank is not None:
            # info["step"]: the control step this observation is for
            parts += track.features(self.bank, info["scene"], info["step"], phys.ctrl, self.step_size,
                                    self.config.track_lookahead)
        return jnp.concatenate(parts).astype(jnp.float32), geo

    # ------------------------------------------------------------------- step
    def _applied_action(self, action: jax.Array, info: dict) -> tuple[jax.Array, jax.Array | None]:
        """(what reaches the arm, the observation-noise key): `action` late
        and noisy where the sim-to-real options say so; updates `info`."""
        applied = action
        if self._delay[1] > 0:
            applied, info["action_queue"] = robust.delay_action(info["action_queue"], action, info["delay"])
        if not self._needs_noise_key:
            return applied, None
        k_obs, k_act, noise_next = jax.random.split(rng.typed(info["noise_rng"]), 3)
        info["noise_rng"] = rng.raw(noise_next)
        if self.config.action_noise > 0:
            applied = jnp.clip(applied + self.config.action_noise * jax.random.normal(k_act, applied.shape), -1.0, 1.0)
        return applied, k_obs

    def _guarded(self, ctrl: jax.Array, new: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(the targets to apply, whether the guard held them): `self_guard`
        keeps `ctrl` where `new` would bring two links within its margin and
        closer than `ctrl` has them (moving apart is always let through)."""
        if self.config.self_guard is None:
            return new, jnp.zeros((), bool)
        held = ~geometry.keeps_clear(self.self_clearance(new), self.self_clearance(ctrl), self.config.self_guard)
        return jnp.where(held, ctrl, new), held

    def _integrate(self, p: PhysicsState, ctrl: jax.Array, info: dict) -> tuple[PhysicsState, jax.Array]:
        """(the next physics state, whether it diverged): a diverged arm is put
        back where it was, at rest; the episode then ends."""
        qpos, qvel = self.physics.step(p.qpos, p.qvel, ctrl, info.get("dynamics"))
        diverged = ~(jnp.isfinite(qpos).all() & jnp.isfinite(qvel).all())
        qpos = jnp.where(diverged, p.qpos, qpos)
        qvel = jnp.where(diverged, jnp.zeros_like(qvel), qvel)
        return PhysicsState(qpos=qpos, qvel=qvel, ctrl=ctrl), diverged

    def _collisions(self, geo: dict) -> dict[str, jax.Array]:
        """What the arm touches this step: the table (where checked), an obstacle, itself."""
        no = jnp.zeros((), bool)
        return {
            "table": geo["table"] < 0.0 if self.config.table_collision else no,
            "obstacle": geo["clearance"] < 0.0 if self.has_obstacles else no,
            "self": geo["self"] < 0.0,
        }

    def _success(self, geo: dict, info: dict, collided: jax.Array) -> tuple[jax.Array, dict]:
        """(success, its metrics): at the first step within the radius ("touch"),
        or once within it and slow for `settle_steps` steps in a row ("settle")."""
        c = self.config
        reached = (geo["dist"] < c.success_radius) & ~collided
        speed = jnp.linalg.norm(geo["ee"] - info["prev_ee"]) / c.ctrl_dt
        if c.success_mode == "touch":
            return reached, {"reached": reached, "ee_speed": speed}
        settled = jnp.where(reached & (speed <= c.settle_speed), info["settled"] + 1, 0)
        info["settled"] = settled
        return settled >= c.settle_steps, {"reached": reached, "ee_speed": speed}

    def _reward_terms(self, geo: dict, qpos: jax.Array, action: jax.Array, prev_action: jax.Array,
                      success: jax.Array, collided: jax.Array, step: jax.Array,
                      reach: dict) -> dict[str, jax.Array]:
        """Every switched-on term, times its scale."""
        c = self.config
        unit = (qpos[: self.model.nu] - self.joint_low) / (self.joint_high - self.joint_low)
        terms = {
            "distance": rewards.distance(geo["dist"]),
            "success": rewards.success(success),
            "collision": rewards.collision(collided),
            "action_rate": rewards.action_rate(action, prev_action),
            "joint_limit": rewards.joint_limit(unit, c.joint_limit_fraction),
        }
        if "proximity" in self._terms:
            terms["proximity"] = rewards.proximity(geo["clearance"], geo["dist"], c.proximity_margin, c.proximity_fade)
        if "self_proximity" in self._terms:
            terms["self_proximity"] = rewards.proximity(geo["self"], geo["dist"], c.self_proximity_margin,
                                                        c.proximity_fade)
        if "hold" in self._terms:
            terms["hold"] = rewards.hold(reach["reached"], reach["ee_speed"], c.settle_speed)
        if "arrival_speed" in self._terms:
            terms["arrival_speed"] = rewards.arrival_speed(reach["reached"], reach["ee_speed"])
        if "collision_horizon" in self._terms:
            remaining = (c.episode_length - step - 1).astype(jnp.float32)
            terms["collision_horizon"] = rewards.collision_horizon(collided, remaining, geo["dist"],
                                                                   self.reward_scales["distance"])
        return {k: v * self.reward_scales[k] for k, v in terms.items()}

    def _tracking_terms(self, qpos: jax.Array, info: dict, step: jax.Array) -> dict[str, jax.Array]:
        """The plan's terms, times their scales; updates info["progress"]."""
        gap = jnp.linalg.norm(qpos - track.reference(self.bank, info["scene"], step))
        progress = track.progress(self.bank, info["scene"], qpos)
        advanced, info["progress"] = progress - info["progress"], progress
        terms = {"tracking": rewards.tracking(gap), "progress": rewards.progress(advanced)}
        return {k: v * self.reward_scales[k] for k, v in terms.items() if k in self._terms}

    def step_episode(self, state: State, action: jax.Array) -> State:
        finite = jnp.isfinite(action)
        action = jnp.clip(jnp.where(finite, action, 0.0), -1.0, 1.0)
        info = dict(state.info)
        applied, k_obs = self._applied_action(action, info)
        if self.config.track_feedforward and self.bank is not None:
            scene, step = info["scene"], info["step"]
            share = track.residual_share(self.bank, scene, step, self.config.track_fade, self.config.track_residual)
            ff = track.feedforward(self.bank, scene, step, state.physics.ctrl, self.step_size)
            applied = jnp.clip(share * applied + ff, -1.0, 1.0)
        ctrl, guarded = self._guarded(state.physics.ctrl, self.commanded(state.physics.ctrl, applied))
        phys, diverged = self._integrate(state.physics, ctrl, info)
        step = state.info["step"] + 1
        obs, geo = self._observe(phys, {**info, "prev_action": action, "step": step}, k_obs)
        if self.config.history > 1:
            obs, info["obs_history"] = robust.push_history(info["obs_history"], obs)
        hits = self._collisions(geo)
        collided = hits["table"] | hits["obstacle"] | hits["self"]
        success, reach = self._success(geo, info, collided)
        terms = self._reward_terms(geo, phys.qpos, action, state.info["prev_action"], success, collided,
                                   state.info["step"], reach)
        if self.bank is not None:
            terms.update(self._tracking_terms(phys.qpos, info, step))
        reward = jnp.where(diverged, 0.0, sum(terms.values()))
        terminated = success | collided | diverged
        truncated = (step >= self.config.episode_length) & ~terminated
        done = (terminated | truncated).astype(jnp.float32)
        episode_return = state.info["episode_return"] + reward
        metrics = {f"reward/{k}": v for k, v in terms.items()}
        metrics.update(
            distance=geo["dist"], success=success.astype(jnp.float32), collision=collided.astype(jnp.float32),
            episode_end=done, episode_return=jnp.where(done > 0, episode_return, 0.0),
            episode_length=jnp.where(done > 0, step, 0).astype(jnp.float32),
            nan_actions=(~finite).any().astype(jnp.float32), physics_resets=diverged.astype(jnp.float32),
            self_guard=guarded.astype(jnp.float32),
            **{k: v.astype(jnp.float32) for k, v in reach.items()},
            **{f"collision_{k}": v.astype(jnp.float32) for k, v in hits.items()},
        )
        info.update(prev_action=action, step=jnp.where(done > 0, 0, step), prev_ee=geo["ee"],
                    episode_return=jnp.where(done > 0, 0.0, episode_return),
                    settled=jnp.where(done > 0, 0, info["settled"]))
        return state.replace(physics=phys, obs=obs, reward=reward, done=done,
                             truncation=truncated.astype(jnp.float32), metrics=metrics, info=info)
