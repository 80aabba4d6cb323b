"""The functional environment API: `reset(key) -> State`, `step(State, action) -> State`.

Environments are written per arm and vectorized with `jax.vmap` outside, as in
Brax and MuJoCo Playground. Episodes reset themselves: when a step ends an
episode, the returned state already holds the next episode's first
observation, and `info["final_obs"]` keeps the last observation of the one that
ended, so PPO can bootstrap from it on truncation.
"""

from __future__ import annotations

import abc
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp
from flax import struct

from armjax.envs import rng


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
    """An environment with automatic reset; subclasses write one episode's logic.

    Besides `reset`/`step`, what the layers above read (action spaces,
    evaluation, deployment, planning), all public:

    * `episode_length`: control steps before the time limit truncates;
    * `observation_layout`: feature name -> slice of one observation frame;
    * `step_size` (nu,): joint-target change (rad) per unit of action;
    * `commanded(ctrl, action)`: the joint targets an action leads to;
    * `collision_margin(qpos, obstacles)` and `clearance(qpos, obstacles)`:
      how far (m) the arm clears the world (table, obstacles), and the obstacles;
    * `self_clearance(qpos)`: how far (m) its links clear each other;
    * `chain` (forward kinematics and Jacobians) and `model` (the MjModel);
    * `obstacle_slots`: how many obstacles a scene may hold.
    """

    episode_length: int
    observation_layout: dict[str, slice]
    step_size: jax.Array
    obstacle_slots: int = 0

    @property
    @abc.abstractmethod
    def observation_size(self) -> int: ...

    @property
    @abc.abstractmethod
    def action_size(self) -> int: ...

    @abc.abstractmethod
    def reset(self, key: jax.Array, task: dict[str, jax.Array] | None = None) -> State:
        """Starts a fresh episode.

        `task`: per-episode task parameters (a curriculum's current stage);
        an env that takes them keeps them in `info["task"]`, and auto-reset
        passes them on to the next episode.
        """

    @abc.abstractmethod
    def step_episode(self, state: State, action: jax.Array) -> State:
        """One control step of the running episode, without resetting."""

    def reset_batch(self, keys: jax.Array, task: dict[str, jax.Array] | None = None) -> State:
        """`jax.vmap(reset)` over a (N, 2) batch of keys, jitted once per env:
        scene sets, evaluations and tests that start batches of episodes
        reuse one compile per batch size instead of tracing a new function
        each call."""
        return self._reset_batch(keys, task)

    @functools.cached_property
    def _reset_batch(self) -> Callable[..., State]:
        return jax.jit(jax.vmap(self.reset))

    def step(self, state: State, action: jax.Array) -> State:
        """One control step; an episode that ends is replaced by a fresh one."""
        state = self.step_episode(state, action)
        next_key, reset_key = rng.split(state.info["rng"])
        fresh = self.reset(reset_key, state.info.get("task"))
        return _swap_in(state, fresh, state.done.astype(bool), next_key)


def _swap_in(state: State, fresh: State, ended: jax.Array, key: jax.Array) -> State:
    """`state` with the ended episodes replaced by `fresh` ones (any batch shape)."""

    def pick(new, old):
        mask = ended.reshape(ended.shape + (1,) * (old.ndim - ended.ndim))
        return jnp.where(mask, new, old)

    info = {
        k: jax.tree.map(pick, fresh.info[k], v) if k in fresh.info else v
        for k, v in state.info.items()
    }
    info["final_obs"] = state.obs
    # an env's key advances only when it starts an episode, so the batched
    # path below needs to split keys for the resetting envs alone
    info["rng"] = pick(key, state.info["rng"])
    return state.replace(
        physics=jax.tree.map(pick, fresh.physics, state.physics),
        obs=pick(fresh.obs, state.obs),
        info=info,
    )


def vector_step(env: Env, states: State, actions: jax.Array, max_resets: int | None = None) -> State:
    """`vmap(env.step)` over a (N,) batch, resetting only the envs that ended.

    The same as `jax.vmap(env.step)` (bitwise for the reach task; float
    rounding may differ where a reset's vectorised code does), but cheaper:
    fresh episodes are drawn only for the environments whose episode ended,
    gathered into compact batches of `max_resets` / 2, instead of for all N
    and then discarded. A step where more end at once (e.g. synchronized
    time limits) takes as many batches as it needs, one after another. One
    batch size is one compile of `reset`, in a loop rather than a switch over
    sizes, so the env step compiles `reset` once. Keep `max_resets` / 2
    above the usual count (a trained obstacle policy ends ~60 of 1024
    episodes a step).
    """
    states = jax.vmap(env.step_episode)(states, actions)
    ended = states.done.astype(bool)
    n = ended.shape[0]
    task = states.info.get("task")

    if max_resets is None or max_resets >= n:
        keys = jax.vmap(rng.split)(states.info["rng"])
        return _swap_in(states, jax.vmap(env.reset)(keys[:, 1], task), ended, keys[:, 0])

    def compact(idx: jax.Array, states: State) -> State:
        safe = jnp.minimum(idx, n - 1)
        keys = jax.vmap(rng.split)(states.info["rng"][safe])
        fresh = jax.vmap(env.reset)(keys[:, 1], jax.tree.map(lambda x: x[safe], task))

        # scatter the fresh episodes over the ended ones (padding is dropped):
        # what `_swap_in` does, without a select over every env and leaf
        def put(old, new):
            return old.at[idx].set(new, mode="drop")

        info = {k: jax.tree.map(put, v, fresh.info[k]) if k in fresh.info else v for k, v in states.info.items()}
        info["rng"] = put(states.info["rng"], keys[:, 0])
        return states.replace(physics=jax.tree.map(put, states.physics, fresh.physics),
                              obs=put(states.obs, fresh.obs), info=info)

    # the ended envs' indices first, in order, then N (padding)
    size = max(1, max_resets // 2)
    count = ended.sum()
    order = jnp.nonzero(ended, size=n + size, fill_value=n)[0]

    def batch(i: jax.Array, states: State) -> State:
        return compact(jax.lax.dynamic_slice(order, (i * size,), (size,)), states)

    final_obs = states.obs
    states = jax.lax.fori_loop(0, (count + size - 1) // size, batch, states)
    return states.replace(info={**states.info, "final_obs": final_obs})


def switch_on_count(
    mask: jax.Array,
    sizes: list[int],
    none: Callable[[Any], Any],
    compact: Callable[[jax.Array, Any], Any],
    every: Callable[[Any], Any],
    operand: Any,
) -> Any:
    """Work on the set rows of a (N,) `mask` at a cost that follows their count.

    `none(operand)` if no row is set; else `compact(idx, operand)` with `idx`
    the set rows' indices padded with N to the smallest of `sizes` that holds
    them all (scatter with `mode="drop"` to ignore the padding; each size is a
    compile of `compact`); else `every(operand)`.
    """
    n = mask.shape[0]

    def branch(size: int) -> Callable[[Any], Any]:
        return lambda x: compact(jnp.nonzero(mask, size=size, fill_value=n)[0], x)

    branches = [none] + [branch(k) for k in sizes] + [every]
    tier = jnp.sum(mask.sum() > jnp.asarray([0] + list(sizes)))
    return jax.lax.switch(tier, branches, operand)
