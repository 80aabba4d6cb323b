"""Evaluation: success, collision, final distance and length over parallel episodes.

    python -m armjax evaluate runs/<name> [episodes=1000] [--video out.mp4]

Every environment plays exactly one episode (no auto-reset); its outcome is
read when it first ends. Deterministic evaluation uses the policy's mode
(mean action, argmax per head); stochastic evaluation samples.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from armjax.envs.base import Env, State
from armjax.normalize import RunningStats
from armjax.ppo import Trainer

Actor = Callable[[State, jax.Array], jax.Array]  # (states, key) -> env commands


def rollout_episodes(
    env: Env,
    act: Callable[[State, jax.Array], jax.Array],
    key: jax.Array,
    episodes: int,
    *,
    record: bool = False,
    states: State | None = None,
    track_min: Callable[[State], jax.Array] | None = None,
) -> tuple[dict[str, jax.Array], Any]:
    """Runs one episode in each of `episodes` envs; `act(states, key) -> env actions`.

    Returns per-episode outcomes (success, collision, final distance, length,
    return) and, with `record`, the (T, N) qpos/target trajectory for rendering.
    Given `states`, those episodes are played (then `key` drives the actions
    alone); `track_min(states) -> (N,)` adds its minimum over each episode as
    `outcome["min_tracked"]`.
    """
    if states is None:
        k_reset, key = jax.random.split(key)
        states = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))
    outcome = _initial_outcome(states, episodes, track_min)
    reach = "reached" in outcome
    radius = getattr(getattr(getattr(env, "config", None), "success", None), "radius", 0.0)

    def body(carry, k):
        states, prev = carry
        nxt = jax.vmap(env.step_episode)(states, act(states, k))
        live = ~prev["ended"]
        first = (nxt.done > 0) & live
        out = _ended_outcome(prev, nxt, first, live)
        if reach:
            out.update(_reach_outcome(prev, nxt.metrics, live, first, nxt.info["step"], radius))
        if track_min is not None:
            out["min_tracked"] = jnp.where(live, jnp.minimum(prev["min_tracked"], track_min(nxt)), prev["min_tracked"])
        states = _freeze(live, nxt, states)
        trace = (states.physics.qpos, states.info["target"]) if record else None
        return (states, out), trace

    (states, out), trace = jax.lax.scan(body, (states, outcome), jax.random.split(key, env.episode_length))
    if record:
        obstacles = states.info.get("obstacles")
        trace = {"qpos": trace[0], "target": trace[1], "obstacles": obstacles}
    return out, trace


def _initial_outcome(states: State, episodes: int, track_min: Callable | None) -> dict[str, jax.Array]:
    zeros = jnp.zeros(episodes)
    outcome = {"ended": jnp.zeros(episodes, bool), "success": zeros, "collision": zeros,
               "final_distance": zeros, "length": zeros, "return": zeros}
    if track_min is not None:
        outcome["min_tracked"] = track_min(states)
    # what a reach env reports besides (armjax.envs.reach): the first entry
    # into the radius, the end effector's speed then, how far it strays after
    if "reached" in states.metrics:
        outcome.update(reached=jnp.zeros(episodes, bool), reach_speed=zeros, reach_step=zeros, overshoot=zeros,
                       **{k: zeros for k in COLLISION_KINDS})
    return outcome


def _ended_outcome(out: dict, nxt: State, first: jax.Array, live: jax.Array) -> dict[str, jax.Array]:
    """The episode-end figures, taken at the step each episode first ends."""
    m = nxt.metrics
    return {
        "ended": out["ended"] | first,
        "success": jnp.where(first, m["success"], out["success"]),
        "collision": jnp.where(first, m["collision"], out["collision"]),
        "final_distance": jnp.where(first, m["distance"], out["final_distance"]),
        "length": jnp.where(first, m["episode_length"], out["length"]),
        "return": out["return"] + jnp.where(live, nxt.reward, 0.0),
    }


def _freeze(live: jax.Array, new: State, old: State) -> State:
    """Finished episodes stay where they ended."""
    return jax.tree.map(lambda n, o: jnp.where(live.reshape(live.shape + (1,) * (n.ndim - 1)), n, o), new, old)


COLLISION_KINDS = ("collision_table", "collision_obstacle", "collision_self")


def _reach_outcome(prev: dict, m: dict, live: jax.Array, first: jax.Array, step: jax.Array,
                   radius: float) -> dict:
    """The reach figures of one step folded into the outcome so far."""
    entry = live & (m["reached"] > 0) & ~prev["reached"]
    after = live & prev["reached"]  # steps after the first entry, while the episode runs
    return {
        "reached": prev["reached"] | entry,
        "reach_speed": jnp.where(entry, m["ee_speed"], prev["reach_speed"]),
        "reach_step": jnp.where(entry, m["episode_length"] + jnp.where(first, 0.0, step), prev["reach_step"]),
        "overshoot": jnp.where(after, jnp.maximum(prev["overshoot"], m["distance"] - radius), prev["overshoot"]),
        **{k: jnp.where(first, m[k], prev[k]) for k in COLLISION_KINDS},
    }


def _percentiles(x: np.ndarray, name: str) -> dict[str, float | None]:
    got = len(x) > 0
    return {f"{name}_p50": float(np.percentile(x, 50)) if got else None,
            f"{name}_p95": float(np.percentile(x, 95)) if got else None}


def summarize(out: dict[str, jax.Array]) -> dict[str, float]:
    out = jax.device_get(out)
    d = np.asarray(out["final_distance"])
    summary = {
        "episodes": int(len(d)),
        "success_rate": float(np.mean(out["success"])),
        "collision_rate": float(np.mean(out["collision"])),
        "final_distance_mean": float(np.mean(d)),
        "final_distance_p95": float(np.percentile(d, 95)),
        "episode_length_mean": float(np.mean(out["length"])),
        "return_mean": float(np.mean(out["return"])),
    }
    return {**summary, **reach_summary(out)}


def reach_summary(out: dict[str, Any]) -> dict[str, float | None]:
    """The touch outcome (ever within the radius), the collisions by kind, and
    at the first entry: the end effector's speed (m/s), the step, and the
    overshoot after it (m beyond the radius; 0 for episodes that end there)."""
    if "reached" not in out:
        return {}
    hit = np.asarray(out["reached"], bool)
    summary = {"reach_rate": float(hit.mean()), **{f"{k}_rate": float(np.mean(out[k])) for k in COLLISION_KINDS}}
    for name in ("reach_speed", "reach_step", "overshoot"):
        summary.update(_percentiles(np.asarray(out[name])[hit], name))
    return summary


def make_actor(trainer: Trainer, params: Any, obs_stats: RunningStats, deterministic: bool) -> Actor:
    """The `act(states, key)` callable of a trained policy."""

    def act(states: State, key: jax.Array) -> jax.Array:
        return trainer.act(params, obs_stats, states.obs, None if deterministic else key, states)

    return act


def evaluation(env: Env, trainer: Trainer, episodes: int) -> Callable[..., dict[str, jax.Array]]:
    """The pure program behind `evaluate`: `(params, obs_stats, key) -> per-episode outcomes`.

    Both modes play in one batch of 2 × `episodes` environments over the same
    scenes (the first half takes the policy's mode, the second samples), so
    the evaluation is one compile; each half computes exactly what a rollout
    of its mode alone would. The parameters are arguments, not constants, so
    the program can be compiled before training has produced them.
    """

    def run(params, obs_stats, key: jax.Array) -> dict[str, jax.Array]:
        k_reset, k_act = jax.random.split(key)
        scenes = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))
        states = jax.tree.map(lambda x: jnp.concatenate([x, x]), scenes)

        def act(states: State, k: jax.Array) -> jax.Array:
            # decoded as one batch: a batched solve (Cartesian spaces) of
            # another size may round differently
            raw = jax.tree.map(lambda a, b: jnp.concatenate([a, b]),
                               trainer.policy(params, obs_stats, states.obs[:episodes]),
                               trainer.policy(params, obs_stats, states.obs[episodes:], k))
            return trainer.decode(raw, states)

        return rollout_episodes(env, act, k_act, 2 * episodes, states=states)[0]

    return run


def jit_evaluation(env: Env, trainer: Trainer, episodes: int) -> Callable[..., dict[str, jax.Array]]:
    """`evaluation` jitted. It runs once per compile, for a fraction of a
    second, so on a CPU it is compiled by XLA's elemental emitters: ~40 %
    faster to compile than the default fusion emitters, the same outcomes
    (distances and returns differ in their last bits; benchmarks/results/choices.md)."""
    return jax.jit(evaluation(env, trainer, episodes), compiler_options=evaluation_options())


def evaluation_options() -> dict | None:
    """XLA's options for the evaluation's compile on this backend (`jit_evaluation`)."""
    return {"xla_cpu_use_fusion_emitters": False} if jax.default_backend() == "cpu" else None


def evaluate(
    env: Env, trainer: Trainer, params: Any, obs_stats: RunningStats, key: jax.Array, episodes: int = 1000,
    program: Callable[..., dict[str, jax.Array]] | None = None,
) -> dict[str, dict[str, float]]:
    """`{"deterministic": {...}, "stochastic": {...}}` over the same `episodes` scenes.

    `program`: `jit_evaluation(env, trainer, episodes)` or its compiled
    form (default: jitted here).
    """
    program = program or jit_evaluation(env, trainer, episodes)
    out = jax.device_get(program(params, obs_stats, key))
    halves = {"deterministic": slice(0, episodes), "stochastic": slice(episodes, None)}
    return {mode: summarize({k: v[h] for k, v in out.items()}) for mode, h in halves.items()}
