"""Scene banks: the whole planning stack run ahead, for the tracking policy.

For each scene (start, Cartesian target, obstacles): IK gives collision-free
goal configurations (`ik`), OMPL plans to the nearest of them (`planners`),
the path is smoothed and timed by TOPP-RA (`trajectory`), and the timed joint
targets are stored per control step (`armjax/envs/reach/track.py` plays
them). Training samples a bank inside the compiled loop, so it never waits on
the planner; the held-out evaluation plans the held-out scenes the same way.

    bank, stats = plan_bank(env, scenes.scene_set(env, 1000))
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import jax
import numpy as np

from armjax.envs.base import Env, State
from armjax.planning.ik import IKConfig, solve_ik
from armjax.planning.planners import OMPLConfig, plan_trajectory
from armjax.planning.trajectory import SplineConfig, TimingConfig


@dataclasses.dataclass(frozen=True)
class BankConfig:
    ik: IKConfig = IKConfig()
    ompl: OMPLConfig = OMPLConfig()
    spline: SplineConfig = SplineConfig()
    timing: TimingConfig = TimingConfig()
    seed: int = 0  # IK's key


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


def plan_bank(env: Env, scenes: State, config: BankConfig = BankConfig(), progress: bool = True
              ) -> tuple[dict[str, Any], BankStats]:
    """(bank arrays for `track.save_bank`, what it took) for every scene of the
    batch `scenes` (first states of `env`'s episodes). A scene without a plan
    holds its start: its trajectory is the start configuration alone."""
    from tqdm.auto import tqdm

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
    for i in tqdm(range(n), desc="plan", unit="scene", disable=not progress):
        t0 = time.perf_counter()
        goals = ik.qpos[i][ik.valid[i]]
        traj = None
        if len(goals):
            _, traj = plan_trajectory(env, _one(host, i), config.ompl, goals, config.spline, config.timing)
        plan_s[i] = time.perf_counter() - t0
        q = starts[i][None] if traj is None else traj.q
        planned[i], steps[i] = traj is not None, 0 if traj is None else len(q)
        path[i] = _padded(q, horizon)
    bank = {"start": starts.astype(np.float32), "target": np.asarray(host.info["target"]),
            "goal_qpos": path[:, -1], "path": path, "length": np.maximum(np.minimum(steps, horizon), 1),
            "obstacles": obstacles}
    return bank, BankStats(planned, np.asarray(ik.valid.any(-1)), ik_s, plan_s, steps)


def select(bank: dict[str, Any], keep: np.ndarray) -> dict[str, Any]:
    """The bank's scenes where `keep` (N,) is true."""
    return jax.tree.map(lambda x: np.asarray(x)[keep], bank)


__all__ = ["BankConfig", "BankStats", "plan_bank", "select"]
