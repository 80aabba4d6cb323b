"""The three layers together: plan (IK → OMPL → spline + TOPP-RA), then track.

`write_training_bank` plans the scenes `arm_track` trains on; `run` plays a
trained tracking policy on the held-out obstacle scenes, each one planned from
its Cartesian target as a user's would be. Both take the task's config and
the planning's (`planning.*`, `PlanningConfig`), as `python -m armjax plan`
composes them:

    write_training_bank(path, envs.make_config("arm_reach_obstacles"), PlanningConfig(scenes=2048))
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from armjax import envs, scenes
from armjax.artifacts import load_run
from armjax.envs.base import Env, State
from armjax.envs.reach import ReachConfig
from armjax.envs.track import bank as track
from armjax.evaluate import make_actor, rollout_episodes
from armjax.planning.bank import BankStats, plan_bank, select
from armjax.planning.config import BankConfig, OMPLConfig, PlanningConfig, TimingConfig
from armjax.render import episode_frames, write_video


# the task whose held-out scenes `run` plays unless told otherwise
HELD_OUT_TASK = "arm_reach_obstacles"


def task_env(task: ReachConfig) -> Env:
    """The env of a task's config: its family's env class (`envs.FAMILIES`)."""
    return envs.FAMILIES[task.family].env(task)


def write_training_bank(path: Path, task: ReachConfig, planning: PlanningConfig = PlanningConfig()
                        ) -> dict[str, Any]:
    """Plans `planning.scenes` scenes of `task` from `planning.scene_seed`
    (over `planning.workers` processes) and writes those with a plan to `path`."""
    if planning.scene_seed == scenes.HELDOUT_SEED:
        raise ValueError(f"planning.scene_seed={planning.scene_seed} is the held-out scenes' seed; "
                         "train on other scenes")
    env = task_env(task)
    bank, stats = plan_bank(env, scenes.scene_set(env, planning.scenes, planning.scene_seed), planning.bank,
                            workers=planning.workers)
    track.save_bank(path, select(bank, stats.planned))
    return {"bank": str(path), "env": task.name, "seed": planning.scene_seed, **stats.summary()}


def held_out(env: Env, n: int, hard: bool) -> State:
    """The held-out obstacle scenes; `hard`: scenes whose obstacles are placed
    on the end effector's straight line to the target (`obstacles.path_offset`
    0), kept where they also cut the straight joint-space line from start to
    goal configuration."""
    if not hard:
        return scenes.scene_set(env, n)
    obstacles = dataclasses.replace(env.config.obstacles, path_offset=0.0)
    env = type(env)(dataclasses.replace(env.config, obstacles=obstacles))
    pool = scenes.scene_set(env, 4 * n)
    blocked = np.asarray(jax.vmap(lambda s: straight_blocked(env, s))(pool))
    keep = np.nonzero(blocked)[0][:n]
    return jax.tree.map(lambda x: x[keep], pool)


def straight_blocked(env: Env, state: State, points: int = 64) -> jax.Array:
    """Whether the straight joint-space line from the start to the goal
    configuration collides (obstacles, table or the arm itself)."""
    t = jnp.linspace(0.0, 1.0, points)[:, None]
    q = state.physics.ctrl + t * (state.info["goal_qpos"] - state.physics.ctrl)
    world = jax.vmap(env.collision_margin, in_axes=(0, None))(q, state.info.get("obstacles"))
    own = jax.vmap(env.self_clearance)(q)
    return ((world < 0) | (own < 0)).any()


def play(env: Env, act: Callable[[State, jax.Array], jax.Array], states: State) -> dict[str, Any]:
    """Each of `states` played once: the held-out figures (`scenes.summarize`)
    and the executed paths' lengths in joint space (rad) and Cartesian space (m)."""
    def clearance(s: State) -> jax.Array:
        return jax.vmap(env.clearance)(s.physics.qpos, s.info["obstacles"])

    def program(states: State, key: jax.Array) -> tuple[dict, jax.Array, jax.Array]:
        out, trace = rollout_episodes(env, act, key, states.obs.shape[0], record=True, states=states,
                                      track_min=clearance)
        q = jnp.concatenate([states.physics.qpos[None], trace["qpos"]])
        ee = jax.vmap(jax.vmap(env.chain.ee_pos))(q)
        joint = jnp.linalg.norm(jnp.diff(q, axis=0), axis=-1).sum(0)
        return out, joint, jnp.linalg.norm(jnp.diff(ee, axis=0), axis=-1).sum(0)

    out, joint, cartesian = jax.device_get(jax.jit(program)(states, jax.random.PRNGKey(scenes.HELDOUT_SEED + 1)))
    out["min_clearance"] = out.pop("min_tracked")
    summary = scenes.summarize(out, states)
    summary.update(path_joint_rad_p50=float(np.median(joint)), path_cartesian_m_p50=float(np.median(cartesian)))
    return summary


class Pushed:
    """`env` with a push at control step `at`: joint angles and the commanded
    targets both moved by `delta` (rad), as a compliant arm is moved by a hand.
    A replayed plan then runs from the wrong place; a tracking policy sees how
    far it is off the plan and must steer back."""

    def __init__(self, env: Env, at: int, delta: np.ndarray):
        self.env, self.at = env, at
        self.delta = jnp.asarray(delta, jnp.float32)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def step_episode(self, state: State, action: jax.Array) -> State:
        hit = state.info["step"] == self.at
        qpos = jnp.clip(state.physics.qpos + jnp.where(hit, self.delta, 0.0), self.env.joint_low, self.env.joint_high)
        ctrl = jnp.where(hit, qpos, state.physics.ctrl)
        physics = state.physics.replace(qpos=qpos, ctrl=ctrl)
        return self.env.step_episode(state.replace(physics=physics), action)


def tracking_states(run_env: Env, bank: dict, directory: Path) -> tuple[Env, State]:
    """(the tracking env over `bank`, the first state of each of its scenes, in order)."""
    path = track.save_bank(directory / "heldout-bank.npz", bank)
    env = type(run_env)(dataclasses.replace(run_env.config, track=dataclasses.replace(run_env.config.track,
                                                                                      bank=str(path))))
    n = len(bank["start"])
    keys = jax.random.split(jax.random.PRNGKey(scenes.HELDOUT_SEED), n)
    return env, jax.jit(jax.vmap(lambda k, i: env.reset(k, None, i)))(keys, jnp.arange(n))


def open_loop(env: Env, bank: dict) -> Callable[[State, jax.Array], jax.Array]:
    """The planner alone: each scene's planned joint targets replayed as actions."""
    step = np.asarray(env.step_size)
    actions = np.clip(np.diff(np.asarray(bank["path"]), axis=1, append=np.asarray(bank["path"])[:, -1:]) / step,
                      -1.0, 1.0)
    table = jnp.asarray(actions, jnp.float32)

    def act(states: State, _key: jax.Array) -> jax.Array:
        return table[jnp.arange(table.shape[0]), jnp.minimum(states.info["step"], table.shape[1] - 1)]

    return act


def write_stack_video(env: Env, act: Callable[[State, jax.Array], jax.Array], states: State, bank: dict,
                      path: Path) -> Path:
    """An mp4 of the first episodes: the planned end-effector path as blue
    dots, the arm as the tracking policy moves it."""
    n = states.obs.shape[0]
    out, trace = jax.device_get(jax.jit(lambda s, k: rollout_episodes(env, act, k, n, record=True, states=s))(
        states, jax.random.PRNGKey(0)))
    planned = [np.asarray(jax.vmap(env.chain.ee_pos)(jnp.asarray(bank["path"][e, : bank["length"][e]])))[::2]
               for e in range(n)]
    write_video(path, episode_frames(env.model, out, trace, fast=True, markers=planned),
                int(round(1.0 / env.config.ctrl_dt)))
    return Path(path)


def run(run_dir: Path, task: ReachConfig | None = None, planning: PlanningConfig = PlanningConfig(),
        video: Path | None = None, video_episodes: int = 4) -> dict[str, Any]:
    """The whole stack on `planning.episodes` held-out scenes of `task`
    (default: HELD_OUT_TASK's preset), planned over `planning.workers`
    processes: figures of the tracking policy and of the planning that fed it.
    The scenes are simulated with the policy's own arm and physics backend."""
    task = envs.make_config(HELD_OUT_TASK) if task is None else task
    policy_run = load_run(run_dir)
    if getattr(policy_run.env, "bank", None) is None:
        raise ValueError(f"{run_dir} is not a tracking policy (its env follows no bank of plans)")
    own = policy_run.env.config
    plain = task_env(dataclasses.replace(task, physics=own.physics, robot=own.robot))
    held = held_out(plain, planning.episodes, planning.hard)
    bank, stats = plan_bank(plain, held, planning.bank, workers=planning.workers)

    env, states = tracking_states(policy_run.env, bank, Path(run_dir))
    act = make_actor(policy_run.trainer, policy_run.params, policy_run.obs_stats, True)
    result = play(env, act, states)
    if video is not None:
        write_stack_video(env, act, jax.tree.map(lambda x: x[:video_episodes], states), bank, video)
    return {"task": task.name, "episodes": int(len(bank["start"])), "hard": planning.hard,
            "planner": planning.ompl.planner, **stats.summary(), "tracking": result}


__all__ = ["HELD_OUT_TASK", "BankConfig", "BankStats", "OMPLConfig", "PlanningConfig", "Pushed", "TimingConfig",
           "held_out", "open_loop", "play", "run", "straight_blocked", "task_env", "tracking_states",
           "write_stack_video", "write_training_bank"]
