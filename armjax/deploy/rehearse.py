"""A deployment rehearsed on a simulated arm: everything the robot side runs, built from a run.

    python -m armjax deploy run runs/<name> --robot sim [--mismatch mass_scale=1.3,latency=2] [--seconds 60]

`build` exports the run's policy (ONNX or NumPy), builds the task model,
the safety checker, the shaper and the controller over a `SimRobot`;
`rehearse` plays held-out scenes on it one after another, paced to the wall
clock or as fast as it runs, and gathers the figures: outcome per episode,
latency per stage, deadline misses, safety events.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import json
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from armjax import envs, safety, scenes
from armjax.artifacts import Run
from armjax.deploy import export
from armjax.deploy.controller import Controller, ControllerConfig, Episode
from armjax.deploy.numpy_policy import NumpyPolicy, OnnxPolicy
from armjax.deploy.observe import Scene, TaskModel, scenes_from_states
from armjax.deploy.remote import ProcessRobot
from armjax.deploy.robot import Mismatch, SimRobot
from armjax.deploy.shaping import ShapingConfig, make_shaper
from armjax.envs.base import Env, PhysicsState, State
from armjax.planning import bank as bank_lib
from armjax.planning.ik import solve_ik_target
from armjax.planning.planners import OMPLConfig, plan_trajectory
from armjax.planning.stack import HELD_OUT_TASK

POLICY_RUNTIMES = ("onnx", "numpy")
# sim: stepped by the controller's commands, in its process; process: its own
# process on its own clock, as a robot is (`armjax.deploy.remote`)
ROBOTS = ("sim", "process")


@dataclasses.dataclass(frozen=True)
class DeployConfig:
    """Every setting of a rehearsal, one default each."""

    runtime: str = "onnx"  # onnx | numpy
    controller: ControllerConfig = ControllerConfig()
    shaping: ShapingConfig = ShapingConfig()
    rules: safety.SafetyRules = safety.SafetyRules()
    mismatch: Mismatch = Mismatch()
    task: str | None = None  # the held-out scenes' task; None: the run's own (the stack's for a tracker)
    robot: str = "sim"  # one of ROBOTS

    def __post_init__(self) -> None:
        if self.runtime not in POLICY_RUNTIMES:
            raise ValueError(f"runtime={self.runtime!r}; choose one of {POLICY_RUNTIMES}")
        if self.robot not in ROBOTS:
            raise ValueError(f"robot={self.robot!r}; choose one of {ROBOTS}")
        if self.robot == "process" and not self.controller.realtime:
            raise ValueError("robot='process' runs on its own clock: the controller must be realtime too")


@dataclasses.dataclass
class Rehearsal:
    controller: Controller
    robot: SimRobot | ProcessRobot
    task: TaskModel
    scene_env: Env  # the env whose held-out scenes are played
    cycles: list[dict] = dataclasses.field(default_factory=list)  # the controller's log of policy cycles

    def close(self) -> None:
        """Ends the robot's process, where it has one."""
        if isinstance(self.robot, ProcessRobot):
            self.robot.close()


def exported_policy(run: Run, runtime: str, directory: Path) -> NumpyPolicy | OnnxPolicy:
    """The run's policy exported into `directory` and loaded for one observation at a time."""
    directory.mkdir(parents=True, exist_ok=True)
    if runtime == "onnx":
        return OnnxPolicy(export.export_onnx(run, directory / "policy.onnx"))
    return NumpyPolicy(export.export_numpy(run, directory / "policy.npz"))


def build(run: Run, config: DeployConfig = DeployConfig(), directory: Path | None = None) -> Rehearsal:
    """The robot side for `run`'s policy on a simulated arm (with `config.mismatch`)."""
    env = run.env
    tracking = getattr(env, "bank", None) is not None
    task_name = config.task or (HELD_OUT_TASK if tracking else None)  # a tracker plays the stack's scenes
    # the held-out scenes of another task are played on this policy's arm
    scene_env = env if task_name is None else envs.make(task_name, physics=env.config.physics,
                                                      robot=env.config.robot)
    planner = _stack_planner(scene_env) if tracking else None
    task = TaskModel(env, planner)
    robot_type = ProcessRobot if config.robot == "process" else functools.partial(SimRobot, realtime=False)
    robot = robot_type(env.model, config.mismatch, config.controller.servo_dt, env.config.ctrl_dt, seed=0)
    policy = exported_policy(run, config.runtime, directory or Path(run.directory or ".") / "deploy")
    checker = safety.SafetyChecker(env, config.rules)
    shaper = make_shaper(config.shaping, env.velocity_limits, config.controller.servo_dt)
    cycles: list[dict] = []
    controller = Controller(robot, task, policy, checker, shaper, config.controller,
                            retreat=_retreat_planner(scene_env, task.home), log=cycles.append)
    return Rehearsal(controller, robot, task, scene_env, cycles)


def _state(env: Env, q: np.ndarray, target: np.ndarray, obstacles: dict | None) -> Any:
    """A minimal env state of one scene for the planners: they read the
    commanded configuration, the target and the obstacles."""
    q = jnp.asarray(q, jnp.float32)
    info = {"target": jnp.asarray(target, jnp.float32)}
    if obstacles is not None:
        info["obstacles"] = {k: jnp.asarray(v) for k, v in obstacles.items()}
    zero = jnp.zeros(())
    return State(physics=PhysicsState(qpos=q, qvel=jnp.zeros_like(q), ctrl=q), obs=jnp.zeros((1,)), reward=zero,
                 done=zero, truncation=zero, metrics={}, info=info)


def _stack_planner(env: Env, config: bank_lib.BankConfig = bank_lib.BankConfig()):
    """The stack's top layers for one scene, as `armjax.planning.bank.plan_bank`
    plans a scene set (the same IK seeds by scene index, the same OMPL seed):
    IK on its target, OMPL, spline and TOPP-RA; the joint targets per policy
    step (cut at the episode's length), or None when no plan is found."""
    ik = jax.jit(functools.partial(solve_ik_target, env, config.ik))
    key = jax.random.PRNGKey(config.seed)

    def plan(scene: Scene) -> np.ndarray | None:
        state = _state(env, scene.start, scene.target, scene.obstacles)
        found = jax.device_get(ik(state.info["target"], state.info.get("obstacles"), state.physics.ctrl,
                                  jax.random.fold_in(key, scene.index)))
        goals = np.asarray(found.qpos)[np.asarray(found.valid)]
        if not len(goals):
            return None
        _, trajectory = plan_trajectory(env, state, config.ompl, goals, config.spline, config.timing)
        return None if trajectory is None else np.asarray(trajectory.q)[: env.episode_length]

    return plan


def _retreat_planner(env: Env, home: np.ndarray, config: OMPLConfig = OMPLConfig()):
    """A collision-checked path from where the arm stopped to home, timed at the control period."""

    def retreat(q: np.ndarray, obstacles: dict | None) -> np.ndarray | None:
        _, trajectory = plan_trajectory(env, _state(env, q[: len(home)], np.zeros(3), obstacles), config,
                                        goals=home[None])
        return None if trajectory is None else np.asarray(trajectory.q)

    return retreat


def held_out_scenes(env: Env, n: int) -> list[Scene]:
    """The first `n` held-out scenes of `env` (`armjax.scenes.scene_set`), the compiled evaluation's own."""
    return scenes_from_states(scenes.scene_set(env, n))


def play(rehearsal: Rehearsal, scene: Scene) -> Episode:
    """One scene on the simulated arm: placed at its start, obstacles posed, then the controller."""
    rehearsal.robot.reset(scene.start)
    rehearsal.robot.set_obstacles(scene.obstacles)
    rehearsal.robot.set_target_marker(scene.target)
    return rehearsal.controller.run(scene)


def rehearse(rehearsal: Rehearsal, scenes_: list[Scene], seconds: float | None = None,
             progress: bool = True, log: Path | None = None) -> dict[str, Any]:
    """Plays `scenes_` in turn (until `seconds` of wall time, where given): the
    report. `log`: a JSONL file of every policy cycle and every episode's
    outcome, written between episodes (not inside the timed loop)."""
    from tqdm.auto import tqdm

    t0, episodes = time.perf_counter(), []
    out = None if log is None else open(log, "w")
    try:
        for i, scene in enumerate(tqdm(scenes_, desc="episodes", unit="ep", disable=not progress)):
            rehearsal.cycles.clear()
            episodes.append(play(rehearsal, scene))
            if out is not None:
                for cycle in rehearsal.cycles:
                    out.write(json.dumps({"episode": i, **cycle}) + "\n")
                out.write(json.dumps({"episode": i, **_episode_row(episodes[-1])}) + "\n")
            if seconds is not None and time.perf_counter() - t0 >= seconds:
                break
    finally:
        if out is not None:
            out.close()
    return report(rehearsal, episodes, time.perf_counter() - t0)


def _episode_row(e: Episode) -> dict[str, Any]:
    return {"outcome": e.outcome, "steps": e.steps, "final_distance": e.final_distance,
            "min_world_margin": e.min_world_margin, "min_self_margin": e.min_self_margin,
            "longest_hold": e.longest_hold,
            "events": [dataclasses.asdict(ev) for ev in e.events]}


def report(rehearsal: Rehearsal, episodes: list[Episode], wall_s: float) -> dict[str, Any]:
    """Outcomes, latency per stage, deadline misses and safety events of a rehearsal."""
    timing = rehearsal.controller.timing
    outcomes = collections.Counter(e.outcome for e in episodes)
    events = collections.Counter(ev.kind for e in episodes for ev in e.events)
    n = max(len(episodes), 1)
    return {
        "episodes": len(episodes), "wall_s": wall_s,
        "success_rate": outcomes["success"] / n, "collision_rate": outcomes["collision"] / n,
        "outcomes": dict(outcomes), "events": dict(events),
        "policy_steps": timing.cycles["policy"], "servo_ticks": timing.cycles["servo"],
        "deadline_misses": dict(timing.misses), "latency": timing.table(),
        "per_episode": [_episode_row(e) for e in episodes],
    }


def print_report(doc: dict[str, Any]) -> None:
    print(f"{doc['episodes']} episodes in {doc['wall_s']:.1f} s: success {doc['success_rate']:.1%}, "
          f"collisions {doc['collision_rate']:.1%}; outcomes {doc['outcomes']}")
    print(f"{doc['policy_steps']} policy steps, {doc['servo_ticks']} servo ticks; deadline misses "
          f"policy {doc['deadline_misses']['policy']}, servo {doc['deadline_misses']['servo']}")
    print(f"{'loop':7s} {'stage':8s} {'n':>8s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>9s}")
    for row in doc["latency"]:
        print(f"{row['loop']:7s} {row['stage']:8s} {row['n']:8d} {row['p50_us']:8.1f} {row['p99_us']:8.1f} "
              f"{row['max_us']:9.1f}")
    print(f"events: {json.dumps(doc['events']) if doc['events'] else 'none'}")
