"""The sim-to-real gap of a reach task as one part: randomized dynamics, the
action's delay and noise, observation noise and the stacked frame history
(`env.robust`, helpers in `armjax/envs/robust.py`).

Each piece is drawn from keys of its own (folded from the reset key, or the
episode's `info["noise_rng"]`), so the task itself (start, target,
obstacles) is the same with or without them, and a piece left at its
default traces nothing.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import mujoco

from armjax.envs import rng, robust
from armjax.envs.base import PhysicsState
from armjax.envs.reach.config import RobustConfig

# qpos, obstacles -> (end effector, the clearances the observation reads)
Measure = Callable[[jax.Array, dict | None], tuple[jax.Array, dict]]


class SimToReal:
    """What stands between the policy and the simulated arm."""

    def __init__(self, config: RobustConfig, model: mujoco.MjModel):
        self.config = config
        self.dynamics = robust.Dynamics(model, config)
        self.delay = robust.check_delay(config.action_delay)
        self.obs_noise = robust.check_obs_noise(config.obs_noise)
        self.noisy_obs = any(v > 0 for v in self.obs_noise.values())
        self.needs_noise_key = self.noisy_obs or config.action_noise > 0
        self.history = config.history
        self.nu = model.nu

    def reset(self, key: jax.Array, info: dict) -> jax.Array | None:
        """The episode's draws into `info`; the first observation-noise key."""
        if self.dynamics.enabled:
            info["dynamics"] = self.dynamics.sample(jax.random.fold_in(key, 1))
        if self.delay[1] > 0:
            info["delay"] = jax.random.randint(jax.random.fold_in(key, 2), (), self.delay[0], self.delay[1] + 1)
            info["action_queue"] = jnp.zeros((self.delay[1], self.nu))
        if not self.needs_noise_key:
            return None
        k_noise, noise_next = jax.random.split(jax.random.fold_in(key, 3))
        info["noise_rng"] = rng.raw(noise_next)
        return k_noise

    def applied(self, action: jax.Array, info: dict) -> tuple[jax.Array, jax.Array | None]:
        """(what reaches the arm, the observation-noise key): `action` late and
        noisy where configured; updates `info`."""
        applied = action
        if self.delay[1] > 0:
            applied, info["action_queue"] = robust.delay_action(info["action_queue"], action, info["delay"])
        if not self.needs_noise_key:
            return applied, None
        k_obs, k_act, noise_next = jax.random.split(rng.typed(info["noise_rng"]), 3)
        info["noise_rng"] = rng.raw(noise_next)
        if self.config.action_noise > 0:
            applied = jnp.clip(applied + self.config.action_noise * jax.random.normal(k_act, applied.shape), -1.0, 1.0)
        return applied, k_obs

    def sense(self, key: jax.Array | None, phys: PhysicsState, info: dict, geo: dict, measure: Measure
              ) -> tuple[jax.Array, jax.Array, jax.Array, dict | None, jax.Array, dict]:
        """(joint angles, velocities, target, obstacles, end effector, clearances)
        as the policy observes them: the true ones (`geo`), or with sensor
        noise those of noisy joint angles, velocities, target and obstacles."""
        target, obstacles = info["target"], info.get("obstacles")
        if not self.noisy_obs:
            return phys.qpos, phys.qvel, target, obstacles, geo["ee"], geo
        qpos, qvel, target, obstacles = robust.noisy_inputs(self.obs_noise, key, phys.qpos, phys.qvel, target,
                                                            obstacles)
        ee, seen = measure(qpos, obstacles)
        return qpos, qvel, target, obstacles, ee, seen

    def first(self, frame: jax.Array, info: dict) -> jax.Array:
        """An episode's first observation: its first frame, `history` times."""
        if self.history == 1:
            return frame
        info["obs_history"] = jnp.broadcast_to(frame, (self.history - 1, frame.shape[0]))
        return robust.push_history(info["obs_history"], frame)[0]

    def stack(self, frame: jax.Array, info: dict) -> jax.Array:
        """The observation of a step: `frame`, then the latest frames before it."""
        if self.history == 1:
            return frame
        obs, info["obs_history"] = robust.push_history(info["obs_history"], frame)
        return obs
