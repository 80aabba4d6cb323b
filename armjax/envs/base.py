"""The functional environment API: `reset(key) -> State`, `step(State, action) -> State`.

Environments are written per arm and vectorized with `jax.vmap` outside, as in
Brax and MuJoCo Playground. Episodes reset themselves: when a step ends an
episode, the returned state already holds the next episode's first
observation, and `info["final_obs"]` keeps the last observation of the one that
ended, so PPO can bootstrap from it on truncation.
"""

from __future__ import annotations

import abc
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class PhysicsState:
    """The complete integration state of one arm."""

    qpos: jax.Array
    qvel: jax.Array
    ctrl: jax.Array


@struct.dataclass
class State:
    physics: PhysicsState
    obs: jax.Array
    reward: jax.Array
    # the episode ended on this step (termination or time limit)
    done: jax.Array
    # ... and it ended by the time limit alone (bootstrap from final_obs)
    truncation: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, Any]


class Env(abc.ABC):
    """An environment with automatic reset; subclasses write one episode's logic."""

    @property
    @abc.abstractmethod
    def observation_size(self) -> int: ...

    @property
    @abc.abstractmethod
    def action_size(self) -> int: ...

    @abc.abstractmethod
    def reset(self, key: jax.Array) -> State:
        """Starts a fresh episode."""

    @abc.abstractmethod
    def step_episode(self, state: State, action: jax.Array) -> State:
        """One control step of the running episode, without resetting."""

    def step(self, state: State, action: jax.Array) -> State:
        """One control step; an episode that ends is replaced by a fresh one."""
        state = self.step_episode(state, action)
        key, reset_key = jax.random.split(state.info["rng"])
        fresh = self.reset(reset_key)
        ended = state.done.astype(bool)  # a scalar: the API is per environment

        def pick(new, old):
            return jnp.where(ended, new, old)

        physics = jax.tree.map(pick, fresh.physics, state.physics)
        info = {k: pick(fresh.info[k], v) if k in fresh.info else v for k, v in state.info.items()}
        info["final_obs"] = state.obs
        info["rng"] = key
        return state.replace(physics=physics, obs=pick(fresh.obs, state.obs), info=info)
