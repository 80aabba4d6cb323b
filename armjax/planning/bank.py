"""Scene banks: the whole planning stack run ahead, for the tracking policy.

For each scene (start, Cartesian target, obstacles): IK gives collision-free
goal configurations (`ik`), OMPL plans to the nearest of them (`planners`),
the path is smoothed and timed by TOPP-RA (`trajectory`), and the timed joint
targets are stored per control step (`armjax/envs/track/` plays
them). Training samples a bank inside the compiled loop, so it never waits on
the planner; the held-out evaluation plans the held-out scenes the same way.

    bank, stats = plan_bank(env, scenes.scene_set(env, 1000))
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Iterator

import jax
import numpy as np

from armjax.envs.base import Env, State
from armjax.planning.config import BankConfig
from armjax.planning.ik import solve_ik
from armjax.planning.planners import plan_trajectory


@dataclasses.dataclass
class BankStats:
    """What planning the bank took, per scene."""

    planned: np.ndarray  # (N,) bool: a trajectory reaches a goal configuration
    reachable: np.ndarray  # (N,) bool: IK found a collision-free goal
    ik_s: float  # the batched IK, all scenes
    plan_s: np.ndarray  # (N,) OMPL + spline + TOPP-RA per scene
    steps: np.ndarray  # (N,) control steps of each trajectory (0: none)

    def subset(self, keep: np.ndarray) -> BankStats:
        """The figures of the scenes where `keep` (N,) is true."""
        return dataclasses.replace(self, planned=self.planned[keep], reachable=self.reachable[keep],
                                   plan_s=self.plan_s[keep], steps=self.steps[keep])

    def summary(self) -> dict[str, Any]:
        planned = self.planned
        return {
            "scenes": int(len(planned)), "planned": float(planned.mean()), "reachable": float(self.reachable.mean()),
            "ik_ms_per_scene": 1e3 * self.ik_s / max(len(planned), 1),
            "plan_ms_p50": float(1e3 * np.median(self.plan_s)), "plan_ms_p95": float(1e3 * np.percentile(self.plan_s, 95)),
            "steps_p50": float(np.median(self.steps[planned])) if planned.any() else None,
        }


def _one(states: State, i: int) -> State:
    return jax.tree.map(lambda x: x[i], states)


def _padded(q: np.ndarray, horizon: int) -> np.ndarray:
    """(horizon, nq): the trajectory's targets, its last one held (cut at the horizon)."""
    q = q[:horizon]
    return np.concatenate([q, np.repeat(q[-1:], horizon - len(q), 0)])


# a worker process's task and scenes, set once by `_start_worker`
_WORKER: dict[str, Any] = {}


def _plan_one(env: Env, scene: State, goals: np.ndarray, config: BankConfig) -> tuple[np.ndarray | None, float]:
    """(the trajectory's joint targets or None, seconds taken) for one scene."""
    t0 = time.perf_counter()
    traj = None
    if len(goals):
        _, traj = plan_trajectory(env, scene, config.ompl, goals, config.spline, config.timing)
    return (None if traj is None else traj.q), time.perf_counter() - t0


def _start_worker(env_type: type, env_config: Any, host: State, config: BankConfig) -> None:
    # one XLA thread a worker: the workers are the parallelism
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false"
    jax.config.update("jax_platforms", "cpu")
    _WORKER.update(env=env_type(env_config), host=host, config=config)


def _plan_chunk(work: list[tuple[int, np.ndarray]]) -> list[tuple[int, np.ndarray | None, float]]:
    w = _WORKER
    return [(i, *_plan_one(w["env"], _one(w["host"], i), goals, w["config"])) for i, goals in work]


def _plans(env: Env, host: State, goals: list[np.ndarray], config: BankConfig, workers: int
           ) -> Iterator[tuple[int, np.ndarray | None, float]]:
    """(scene, joint targets or None, seconds) per scene, in completion order:
    here, or over `workers` processes (each builds the task and its checker
    once, a few seconds, then plans chunks of scenes)."""
    if workers <= 1:
        for i, g in enumerate(goals):
            yield (i, *_plan_one(env, _one(host, i), g, config))
        return
    work = list(enumerate(goals))
    parts = max(8 * workers, len(work) // 32)  # small chunks: the load balances, the progress moves
    chunks = [work[k::parts] for k in range(parts)]
    context = multiprocessing.get_context("spawn")  # JAX's threads do not survive a fork
    with ProcessPoolExecutor(workers, context, _start_worker, (type(env), env.config, host, config)) as pool:
        for done in as_completed([pool.submit(_plan_chunk, c) for c in chunks if c]):
            yield from done.result()


def plan_bank(env: Env, scenes: State, config: BankConfig = BankConfig(), progress: bool = True,
              workers: int = 1) -> tuple[dict[str, Any], BankStats]:
    """(bank arrays for `track.save_bank`, what it took) for every scene of the
    batch `scenes` (first states of `env`'s episodes), planned here or over
    `workers` processes. A scene without a plan holds its start: its
    trajectory is the start configuration alone."""
    from tqdm.auto import tqdm

    if workers < 1:
        raise ValueError(f"workers={workers}: must be >= 1")
    n, horizon = int(scenes.obs.shape[0]), env.episode_length
    # one copy to the host: slicing a device pytree costs a dispatch per leaf
    # and scene (13 ms a scene on 2 cores), which is not planning
    host = jax.device_get(scenes)
    obstacles = host.info.get("obstacles")
    starts = np.asarray(host.physics.ctrl, np.float64)
    t0 = time.perf_counter()
    ik = jax.device_get(solve_ik(env, scenes.info["target"], scenes.info.get("obstacles"), scenes.physics.ctrl,
                                 config=config.ik, key=jax.random.PRNGKey(config.seed)))
    ik_s = time.perf_counter() - t0
    path = np.zeros((n, horizon, starts.shape[1]), np.float32)
    planned, plan_s, steps = np.zeros(n, bool), np.zeros(n), np.zeros(n, np.int32)
    goals = [ik.qpos[i][ik.valid[i]] for i in range(n)]
    for i, q, seconds in tqdm(_plans(env, host, goals, config, workers), total=n, desc="plan", unit="scene",
                              disable=not progress):
        plan_s[i] = seconds
        planned[i], steps[i] = q is not None, 0 if q is None else len(q)
        path[i] = _padded(starts[i][None] if q is None else q, horizon)
    bank = {"start": starts.astype(np.float32), "target": np.asarray(host.info["target"]),
            "goal_qpos": path[:, -1], "path": path, "length": np.maximum(np.minimum(steps, horizon), 1),
            "obstacles": obstacles}
    return bank, BankStats(planned, np.asarray(ik.valid.any(-1)), ik_s, plan_s, steps)


def select(bank: dict[str, Any], keep: np.ndarray) -> dict[str, Any]:
    """The bank's scenes where `keep` (N,) is true."""
    return jax.tree.map(lambda x: np.asarray(x)[keep], bank)


__all__ = ["BankConfig", "BankStats", "plan_bank", "select"]
