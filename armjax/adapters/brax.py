"""The armjax reach tasks as a Brax `Env`, for `brax.training` (MJX physics).

    from brax.training.agents.ppo import train as ppo
    from armjax.adapters.brax import BraxReach
    env = BraxReach("arm_reach")
    make_policy, params, _ = ppo.train(env, num_timesteps=..., episode_length=100, ...)

The armjax environment is already pure JAX per arm, so the adapter only maps
states: the whole armjax `State` (physics and task info: target, obstacles,
previous action, key) travels as Brax's `pipeline_state`, and `obs`, `reward`,
`done` and a few `metrics` are copied out of it.

Episodes are left to Brax. `step` is armjax's non-resetting `step_episode`,
and the armjax time limit is pushed out of reach, so that Brax's
`EpisodeWrapper` (time limit, `info["truncation"]`) and `AutoResetWrapper`
(reset) manage episodes as they do for any Brax env. One difference follows
from Brax's design: its `AutoResetWrapper` does not draw a new episode, it
restores the *first* state the env slot was reset to (`first_pipeline_state`,
`first_obs`). Every episode of one slot therefore has the same start pose and
target (and obstacles) until the trainer resets the whole batch again
(`num_resets_per_eval` in Brax PPO). armjax's own auto-reset draws a fresh
episode every time. Brax's evaluator resets with new keys on every run, so
its eval metrics do measure new targets.
"""

from __future__ import annotations

from typing import Any

import jax
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State as BraxState

from armjax import envs as armjax_envs
from armjax.envs.base import Env as ArmjaxEnv

# armjax metrics exposed as Brax metrics (summed per episode by EpisodeWrapper,
# so "success" becomes the fraction of episodes that reached the target)
METRICS = ("success", "collision", "distance")
# an armjax step counter that never hits its own time limit
NO_TIME_LIMIT = 2**30


class BraxReach(BraxEnv):
    """A Brax view of one armjax reach environment (vmapped by Brax's wrappers)."""

    def __init__(
        self,
        env_name: str = "arm_reach",
        physics: str = "mjx",
        env: ArmjaxEnv | None = None,
        **overrides: Any,
    ):
        if env is None:
            overrides.setdefault("episode_length", NO_TIME_LIMIT)
            env = armjax_envs.make(env_name, physics=physics, **overrides)
        self.env = env

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def backend(self) -> str:
        return getattr(self.env.physics, "name", "mjx")

    def _wrap(self, s: Any, info: dict[str, Any]) -> BraxState:
        return BraxState(
            pipeline_state=s,
            obs=s.obs,
            reward=s.reward,
            done=s.done,
            metrics={k: s.metrics[k] for k in METRICS},
            info=info,
        )

    def reset(self, rng: jax.Array) -> BraxState:
        return self._wrap(self.env.reset(rng), {})

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        s = self.env.step_episode(state.pipeline_state, action)
        # Brax's wrappers keep their bookkeeping (steps, truncation, first
        # state, episode metrics) in info; pass it through untouched
        return self._wrap(s, dict(state.info))


__all__ = ["BraxReach", "METRICS", "NO_TIME_LIMIT"]
