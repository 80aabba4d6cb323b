"""The armjax reach tasks as Gymnasium environments.

    import gymnasium as gym
    import armjax.adapters.gymnasium  # registers the ids below
    env = gym.make("armjax/ArmReach-v0")                     # one arm
    vec = gym.make_vec("armjax/ArmReach-v0", num_envs=16,     # a batch
                       vectorization_mode="vector_entry_point")

How it steps: both classes wrap the armjax environment itself (jitted
`env.reset` / `env.step_episode`, and for the batch `vector_step`), with
numpy in and out. With the default `physics="mujoco"` the physics inside those
jitted functions is one `jax.pure_callback` into `mujoco.batch.Batch`, so a
`VectorEnv.step` is a single MuJoCo C batch step over all arms plus the
task's JAX kinematics and reward: observations, actions and rewards are the
armjax environment's, bit for bit, not a reimplementation.

Auto-reset (`ArmReachVectorEnv`): Gymnasium's `AutoresetMode.SAME_STEP`,
which is what armjax does natively. The step that ends an episode returns the
next episode's first observation; the last one is in `info["final_obs"]` (an
object array, `None` where no episode ended, mask `info["_final_obs"]`) and
the episode summary in `info["final_info"]`.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces as gym_spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from armjax import envs as armjax_envs
from armjax.adapters import GYMNASIUM_IDS
from armjax.envs.base import Env as ArmjaxEnv
from armjax.envs.base import State, vector_step

# per-step metrics copied into `info`, as numpy scalars (single) or (N,) arrays
INFO_METRICS = ("distance", "success", "collision")


def _spaces(env: ArmjaxEnv) -> tuple[gym_spaces.Box, gym_spaces.Box]:
    obs = gym_spaces.Box(-np.inf, np.inf, (env.observation_size,), np.float32)
    act = gym_spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)
    return obs, act


def _actions(action: Any, shape: tuple[int, ...]) -> jax.Array:
    """`action` as float32 of `shape`, or one clear error naming both shapes."""
    a = np.asarray(action, np.float32)
    if a.shape != shape:
        raise ValueError(f"action of shape {a.shape}; this env takes shape {shape} (joint commands in [-1, 1])")
    return jnp.asarray(a)


def _make(env_name: str, physics: str, overrides: dict[str, Any]) -> ArmjaxEnv:
    return armjax_envs.make(env_name, physics=physics, **overrides)


class ArmReachEnv(gymnasium.Env):
    """One arm of an armjax reach task (`arm_reach`, `arm_reach_obstacles`).

    Episodes end by success, collision or divergence (`terminated`) or by the
    task's `episode_length` (`truncated`); the env does not reset itself.
    """

    metadata = {"render_modes": []}

    def __init__(self, env_name: str = "arm_reach", physics: str = "mujoco", **overrides: Any):
        self.env = _make(env_name, physics, overrides)
        self.observation_space, self.action_space = _spaces(self.env)
        self._reset = jax.jit(self.env.reset)
        self._step = jax.jit(self.env.step_episode)
        self._state: State | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # the armjax key comes from the Gymnasium generator, so seed=None
        # continues the seeded sequence as Gymnasium expects
        key = jax.random.PRNGKey(int(self.np_random.integers(2**31)))
        self._state = self._reset(key)
        return np.asarray(self._state.obs), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        self._state = self._step(self._state, _actions(action, self.action_space.shape))
        s = jax.device_get(
            (self._state.obs, self._state.reward, self._state.done, self._state.truncation, self._state.metrics)
        )
        obs, reward, done, trunc, metrics = s
        truncated = bool(trunc > 0)
        terminated = bool(done > 0) and not truncated
        info = {k: float(metrics[k]) for k in INFO_METRICS}
        info["is_success"] = bool(metrics["success"] > 0)
        return np.asarray(obs), float(reward), terminated, truncated, info


class ArmReachVectorEnv(VectorEnv):
    """`num_envs` arms stepped as one MuJoCo C batch, auto-resetting in the same step."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        env_name: str = "arm_reach",
        physics: str = "mujoco",
        max_resets: int | None = None,
        **overrides: Any,
    ):
        self.env = _make(env_name, physics, overrides)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _spaces(self.env)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)
        env = self.env
        # as the trainer does: fresh episodes drawn only for the envs that ended
        self.max_resets = max(1, num_envs // 16) if max_resets is None else max_resets
        self._reset = env.reset_batch
        self._step = jax.jit(lambda s, a: vector_step(env, s, a, self.max_resets))
        self._state: State | None = None

    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts every arm's episode. `seed=s` gives the keys `split(PRNGKey(s), num_envs)`."""
        if isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise ValueError(f"got {len(seed)} seeds for {self.num_envs} envs")
            keys = jnp.stack([jax.random.PRNGKey(int(s)) for s in seed])
            super().reset(seed=int(seed[0]))
        else:
            super().reset(seed=seed)
            root = seed if seed is not None else int(self.np_random.integers(2**31))
            keys = jax.random.split(jax.random.PRNGKey(root), self.num_envs)
        self._state = self._reset(keys)
        return np.asarray(self._state.obs), {}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        self._state = self._step(self._state, _actions(actions, self.action_space.shape))
        st = self._state
        obs, reward, done, trunc, metrics, final_obs = jax.device_get(
            (st.obs, st.reward, st.done, st.truncation, st.metrics, st.info["final_obs"])
        )
        ended = done > 0
        truncated = trunc > 0
        terminated = ended & ~truncated
        info: dict[str, Any] = {k: np.asarray(metrics[k]) for k in INFO_METRICS}
        if ended.any():
            fo = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(ended):
                fo[i] = final_obs[i]
            info["final_obs"], info["_final_obs"] = fo, ended
            final = {
                "is_success": metrics["success"] > 0,
                "episode_return": metrics["episode_return"],
                "episode_length": metrics["episode_length"],
            }
            final.update({f"_{k}": ended for k in list(final)})
            info["final_info"], info["_final_info"] = final, ended
        return np.asarray(obs), np.asarray(reward), terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        self._state = None


def _vector_entry(num_envs: int, env_name: str = "arm_reach", **kwargs: Any) -> ArmReachVectorEnv:
    # make_vec passes render_mode and such; the batch takes task options only
    kwargs.pop("render_mode", None)
    return ArmReachVectorEnv(num_envs, env_name=env_name, **kwargs)


def register() -> None:
    """Registers the gymnasium ids (done on import; safe to call again)."""
    for env_id, name in GYMNASIUM_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            env_id,
            entry_point=f"{__name__}:ArmReachEnv",
            vector_entry_point=f"{__name__}:_vector_entry",
            kwargs={"env_name": name},
        )


register()

__all__ = ["ArmReachEnv", "ArmReachVectorEnv", "register", "INFO_METRICS"]
