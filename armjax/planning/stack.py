"""The three layers together: plan (IK → OMPL → spline + TOPP-RA), then track.

`write_training_bank` plans the scenes `arm_track` trains on; `run` plays a
trained tracking policy on the held-out obstacle scenes, each one planned from
its Cartesian target as a user's would be.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax
import numpy as np

from armjax import envs, scenes
from armjax.artifacts import load_run
from armjax.envs.base import Env, State
from armjax.envs.reach import track
from armjax.planning.bank import BankConfig, BankStats, plan_bank, select, training_scenes
from armjax.planning.planners import OMPLConfig


def write_training_bank(path: Path, env_name: str, n: int, seed: int, config: BankConfig = BankConfig()
                        ) -> dict[str, Any]:
    """Plans `n` scenes of `env_name` from `seed` and writes those with a plan to `path`."""
    if seed == scenes.HELDOUT_SEED:
        raise ValueError(f"--seed={seed} is the held-out scenes' seed; train on other scenes")
    env = envs.make(env_name)
    bank, stats = plan_bank(env, training_scenes(env, n, seed), config)
    track.save_bank(path, select(bank, stats.planned))
    return {"bank": str(path), "env": env_name, "seed": seed, **stats.summary()}


def held_out(env: Env, n: int, hard: bool) -> State:
    """The held-out obstacle scenes; `hard`: only those where an obstacle cuts
    the straight joint-space line from start to goal configuration."""
    if not hard:
        return scenes.scene_set(env, n)
    pool = scenes.scene_set(env, 8 * n)
    blocked = np.asarray(jax.vmap(lambda s: straight_blocked(env, s))(pool))
    keep = np.nonzero(blocked)[0][:n]
    return jax.tree.map(lambda x: x[keep], pool)


def straight_blocked(env: Env, state: State, points: int = 64) -> jax.Array:
    """Whether the straight joint-space line from the start to the goal
    configuration collides (obstacles, table or the arm itself)."""
    t = jax.numpy.linspace(0.0, 1.0, points)[:, None]
    q = state.physics.ctrl + t * (state.info["goal_qpos"] - state.physics.ctrl)
    world = jax.vmap(env.collision_margin, in_axes=(0, None))(q, state.info.get("obstacles"))
    own = jax.vmap(env.self_clearance)(q)
    return ((world < 0) | (own < 0)).any()


def _play(run_env: Env, policy: Any, bank: dict, directory: Path) -> dict[str, Any]:
    """The tracking policy on every scene of `bank`, once, in bank order."""
    path = track.save_bank(directory / "heldout-bank.npz", bank)
    env = type(run_env)(dataclasses.replace(run_env.config, track_bank=str(path)))
    n = len(bank["start"])
    states = jax.jit(jax.vmap(lambda k, i: env.reset(k, None, i)))(jax.random.split(jax.random.PRNGKey(scenes.HELDOUT_SEED), n),
                                                 jax.numpy.arange(n))
    act = policy(env)
    out = jax.jit(lambda s, k: scenes.play(env, act, s, k))(states, jax.random.PRNGKey(scenes.HELDOUT_SEED + 1))
    return scenes.summarize(out, states)


def run(run_dir: Path, episodes: int, hard: bool, config: BankConfig = BankConfig(),
        video: Path | None = None, video_episodes: int = 4) -> dict[str, Any]:
    """The whole stack on the held-out scenes: figures of the tracking policy
    and of the planning that fed it."""
    from armjax.evaluate import make_actor

    policy_run = load_run(run_dir)
    if policy_run.env.bank is None:
        raise ValueError(f"{run_dir} is not a tracking policy (its env has no track_bank)")
    plain = envs.make("arm_reach_obstacles", physics=policy_run.env.config.physics)
    held = held_out(plain, episodes, hard)
    bank, stats = plan_bank(plain, held, config)

    def policy(env: Env):
        return make_actor(policy_run.trainer, policy_run.params, policy_run.obs_stats, True)

    result = _play(policy_run.env, policy, bank, Path(run_dir))
    return {"episodes": int(len(bank["start"])), "hard": hard, "planner": config.ompl.planner,
            **stats.summary(), "tracking": result}


__all__ = ["BankConfig", "BankStats", "OMPLConfig", "held_out", "run", "straight_blocked", "write_training_bank"]
