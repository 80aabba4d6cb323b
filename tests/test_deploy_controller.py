"""The robot-side loop (`armjax.deploy.controller`) and its task model
(`armjax.deploy.observe`): the twin of the env, and every fault injected."""

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import envs, scenes
from armjax.safety import RULES, Verdict
from armjax.deploy.controller import Controller, ControllerConfig
from armjax.deploy.observe import Scene, TaskModel, scenes_from_states
from armjax.deploy.robot import SimRobot
from armjax.deploy.shaping import NoShaping


class PassChecker:
    """Lets every command through: the controller's own handling under test."""

    def check(self, qpos, qvel, prev_target, target, obstacles):
        return target, Verdict(0, -1)


class TrippingChecker:
    """Fires its jump rule on every command, and holds."""

    def check(self, qpos, qvel, prev_target, target, obstacles):
        return prev_target, Verdict(1 << RULES.index("jump"), RULES.index("jump"))


class HalvingChecker:
    """Fires on every command and lets half of it through: the arm still moves."""

    def check(self, qpos, qvel, prev_target, target, obstacles):
        return (prev_target + target) / 2, Verdict(1 << RULES.index("jump"), RULES.index("jump"))


class GoalPolicy:
    """Steers the commanded targets straight at the scene's goal configuration
    (observation feature `qpos` back to radians): a policy that reaches."""

    def __init__(self, task: TaskModel, env):
        self.task, self.goal = task, None
        self.qpos = env.observation_layout["qpos"]

    def __call__(self, obs):
        q = self.task.mid + obs[self.qpos] * self.task.half
        return np.clip((self.goal - q) / self.task.step_size, -1.0, 1.0)


@pytest.fixture(scope="module")
def held(obstacle_env):
    return scenes.scene_set(obstacle_env, 6)


@pytest.fixture(scope="module")
def open_scenes(reach_env):
    """Scenes without obstacles: the scripted straight-line policy reaches them."""
    return scenes_from_states(scenes.scene_set(reach_env, 6))


def _controller(env, policy=None, checker=None, retreat=None, **config):
    task = TaskModel(env)
    robot = SimRobot(env.model, realtime=False)
    policy = policy or GoalPolicy(task, env)
    ctl = Controller(robot, task, policy, checker or PassChecker(), NoShaping(env.action_size),
                     ControllerConfig(realtime=False, **config), retreat=retreat)
    return ctl, robot, task, policy


def _play(ctl, robot, scene, policy=None):
    robot.reset(scene.start)
    if isinstance(policy, GoalPolicy):
        policy.goal = scene.goal_qpos
    return ctl.run(scene)


def test_task_model_is_the_env_twin(obstacle_env, held):
    """Observation, commands and outcome equal the env's along random-action episodes."""
    _twin(obstacle_env, held)


def test_task_model_is_the_env_twin_for_an_arm_whose_joints_turn_twice():
    """The UR5e's ±2π joints add (sin, cos) features; the robot side computes them alike."""
    env = envs.make("arm_reach_workspace", robot="ur5e", physics="mujoco", turn_obs=True)
    assert "qpos_turn" in env.observation_layout and len(env.turns) == 5  # all but the ±π elbow
    _twin(env, scenes.scene_set(env, 3))


def _twin(env, held):
    task = TaskModel(env)
    step = jax.jit(env.step_episode)
    rng = np.random.default_rng(0)
    for i, scene in enumerate(scenes_from_states(held)[:3]):
        s = jax.tree.map(lambda x: x[i], held)
        assert task.start(scene) is None
        obs = task.observe(*(np.asarray(x) for x in (s.physics.qpos, s.physics.qvel, s.physics.ctrl)),
                           np.zeros(env.action_size), 0)
        np.testing.assert_allclose(obs, np.asarray(s.obs), atol=1e-5)
        for t in range(25):
            a = rng.uniform(-1, 1, env.action_size).astype(np.float32)
            want = task.command(np.asarray(s.physics.ctrl, np.float64), a, t)
            s = step(s, jnp.asarray(a))
            np.testing.assert_allclose(want, np.asarray(s.physics.ctrl), atol=1e-6)
            q = np.asarray(s.physics.qpos)
            obs = task.observe(q, np.asarray(s.physics.qvel), np.asarray(s.physics.ctrl), a, t + 1)
            np.testing.assert_allclose(obs, np.asarray(s.obs), atol=1e-5)
            _, world, own, success = task.judge(q, t + 1)
            assert success == bool(s.metrics["success"]) and (world < 0 or own < 0) == bool(s.metrics["collision"])
            if s.done:
                break


def test_task_model_follows_the_plan_as_the_tracking_env(track_env):
    """A tracking policy's plan features and feed-forward, past the plan's end,
    as the env computes them; a scene whose plan fails is refused unmoved."""
    env, bank = track_env, track_env.bank
    plans = {i: np.asarray(bank.path[i, : int(bank.length[i])]) for i in range(bank.size)}
    task = TaskModel(env, planner=lambda scene: plans[scene.index])
    step, reset = jax.jit(env.step_episode), jax.jit(env.reset)
    rng = np.random.default_rng(1)
    for i in range(bank.size):
        s = reset(jax.random.PRNGKey(i), None, jnp.asarray(i))
        scene = Scene(np.asarray(s.physics.qpos), np.asarray(s.info["target"]),
                      {k: np.asarray(v) for k, v in s.info["obstacles"].items()}, index=i)
        assert task.start(scene) is None
        for t in range(len(plans[i]) + 4):
            ctrl = np.asarray(s.physics.ctrl, np.float64)
            obs = task.observe(np.asarray(s.physics.qpos), np.asarray(s.physics.qvel), ctrl,
                               np.asarray(s.info["prev_action"]), t)
            np.testing.assert_allclose(obs, np.asarray(s.obs), atol=1e-5)
            a = rng.uniform(-0.3, 0.3, env.action_size).astype(np.float32)
            want = task.command(ctrl, a, t)
            s = step(s, jnp.asarray(a))
            np.testing.assert_allclose(want, np.asarray(s.physics.ctrl), atol=1e-6)
    refused = TaskModel(env, planner=lambda scene: None)
    robot = SimRobot(env.model, realtime=False)
    ctl = Controller(robot, refused, lambda obs: np.zeros(6), PassChecker(), NoShaping(6),
                     ControllerConfig(realtime=False))
    ep = ctl.run(scene)
    assert ep.outcome == "plan_failed" and robot.time == 0.0
    with pytest.raises(ValueError, match="a tracking policy needs a planner"):
        TaskModel(env)


def test_a_reaching_policy_succeeds_through_the_controller(reach_env, open_scenes):
    ctl, robot, task, policy = _controller(reach_env)
    outcomes = [_play(ctl, robot, sc, policy).outcome for sc in open_scenes]
    assert outcomes.count("success") == len(outcomes), outcomes
    t = ctl.timing
    assert t.cycles["servo"] == 9 * t.cycles["policy"]  # 10 servo ticks a policy step, the first the policy's
    assert {r["stage"] for r in t.table()} >= {"read", "observe", "infer", "check", "shape", "command", "cycle"}


def test_out_of_reach_target_is_refused_before_the_arm_moves(reach_env, open_scenes):
    ctl, robot, task, policy = _controller(reach_env)
    scene = dataclasses.replace(open_scenes[0], target=np.array([3.0, 0.0, 0.5]))
    robot.reset(scene.start)
    ep = ctl.run(scene)
    assert ep.outcome == "refused" and "beyond the arm's reach" in ep.events[0].detail
    assert robot.time == 0.0  # not one servo tick


@pytest.mark.parametrize("fault", ["lost", "stale", "raise"])
def test_lost_or_stale_state_stops_the_arm(reach_env, open_scenes, fault):
    ctl, robot, task, policy = _controller(reach_env)
    scene = open_scenes[0]
    robot.reset(scene.start)
    policy.goal = scene.goal_qpos
    robot.inject_fault(fault)
    ep = ctl.run(scene)
    assert ep.outcome == "stopped" and robot.stopped
    assert ep.events[-1].kind == ("stale" if fault == "stale" else "lost")


def test_inference_overrun_holds_the_last_safe_command(reach_env, open_scenes):
    class Slow(GoalPolicy):
        calls = 0

        def __call__(self, obs):
            Slow.calls += 1
            if Slow.calls == 3:
                time.sleep(0.1)
            return super().__call__(obs)

    task_env = reach_env
    ctl, robot, task, _ = _controller(task_env, inference_budget=0.05)  # far above a loaded machine's stalls
    policy = Slow(task, task_env)
    ctl.policy = policy
    ep = _play(ctl, robot, open_scenes[0], policy)
    overruns = [e for e in ep.events if e.kind == "overrun"]
    assert len(overruns) == 1 and ep.outcome == "success"


@pytest.mark.parametrize("fault", ["nonfinite", "checker_trips"])
def test_nonfinite_or_repeated_trips_stop_then_retreat_home(reach_env, open_scenes, fault):
    home_calls = []

    def retreat(q, obstacles):
        home_calls.append(q)
        return np.linspace(q, task_home, 20)

    class NaNAt(GoalPolicy):
        step = 0

        def __call__(self, obs):
            NaNAt.step += 1
            return np.full(6, np.nan) if NaNAt.step == 4 else super().__call__(obs)

    env = reach_env
    checker = TrippingChecker() if fault == "checker_trips" else None
    ctl, robot, task, policy = _controller(env, checker=checker, retreat=retreat, trips_to_stop=3)
    task_home = task.home
    if fault == "nonfinite":
        policy = ctl.policy = NaNAt(task, env)
    ep = _play(ctl, robot, open_scenes[0], policy)
    kinds = [e.kind for e in ep.events]
    assert ep.outcome == "retreated" and fault in kinds and "retreat" in kinds and len(home_calls) == 1
    if fault == "checker_trips":
        assert kinds.count("safety:jump") == 3
    np.testing.assert_allclose(robot.true_state().qpos, task_home, atol=0.05)


def test_a_checker_that_shortens_commands_never_stops_the_arm(reach_env, open_scenes):
    ctl, robot, task, policy = _controller(reach_env, checker=HalvingChecker(), trips_to_stop=2)
    ep = _play(ctl, robot, open_scenes[0], policy)
    kinds = [e.kind for e in ep.events]
    assert ep.outcome == "success" and "checker_trips" not in kinds and kinds.count("safety:jump") >= 3


class PlannedTask(TaskModel):
    """A reach task with a plan: its command for a zero action steps the
    targets straight at the goal configuration, as a tracking task's follows its plan."""

    goal = None

    def command(self, ctrl, action, step):
        if not np.any(action):
            return ctrl + np.clip(self.goal - ctrl, -self.step_size, self.step_size)
        return super().command(ctrl, action, step)


class PlanOnlyChecker:
    """Holds every command but the plan's next step."""

    def __init__(self, task):
        self.task = task

    def check(self, qpos, qvel, prev_target, target, obstacles):
        if np.allclose(target, self.task.command(prev_target, np.zeros_like(target), 0)):
            return target, Verdict(0, -1)
        return prev_target, Verdict(1 << RULES.index("jump"), RULES.index("jump"))


def test_a_held_command_falls_back_to_the_plan(reach_env, open_scenes):
    """Where the checker holds the policy's command, the plan's next target is
    tried instead: the arm follows the plan to the goal, never stopped."""
    task = PlannedTask(reach_env)
    robot = SimRobot(reach_env.model, realtime=False)
    policy = GoalPolicy(task, reach_env)
    ctl = Controller(robot, task, policy, PlanOnlyChecker(task), NoShaping(reach_env.action_size),
                     ControllerConfig(realtime=False, trips_to_stop=2))
    scene = open_scenes[0]
    task.goal = scene.goal_qpos
    ep = _play(ctl, robot, scene, policy)
    kinds = [e.kind for e in ep.events]
    assert ep.outcome == "success" and "checker_trips" not in kinds and kinds.count("plan_fallback") >= 3
    assert ep.longest_hold == 0


def test_bad_controller_settings_name_the_value(reach_env):
    with pytest.raises(ValueError, match="servo_dt=0.003: the policy period 0.02 s must be a whole number"):
        _controller(reach_env, servo_dt=0.003)
    with pytest.raises(ValueError, match="trips_to_stop=0: must be >= 1"):
        ControllerConfig(trips_to_stop=0)
    with pytest.raises(ValueError, match="rt_priority=0: a SCHED_FIFO priority is 1-99"):
        ControllerConfig(rt_priority=0)


def test_a_realtime_priority_holds_for_the_episode_only(reach_env, open_scenes):
    """SCHED_FIFO while the episode runs, the thread's own scheduler again after (where permitted)."""
    import os

    before = os.sched_getscheduler(0)
    ctl, robot, task, policy = _controller(reach_env, rt_priority=1)
    seen = []
    ctl.log = lambda row: seen.append(os.sched_getscheduler(0))
    try:
        _play(ctl, robot, open_scenes[0], policy)
    except PermissionError:
        pytest.skip("no CAP_SYS_NICE here")
    assert seen and set(seen) == {os.SCHED_FIFO} and os.sched_getscheduler(0) == before


def test_warming_runs_the_policy_again_and_changes_nothing(reach_env, open_scenes):
    """Paced, the wait before each policy cycle runs the policy and the
    checker on the last inputs once more; every commanded setpoint, the
    outcome and the events stay the same."""
    from armjax.safety import SafetyChecker

    runs = {}
    for warm in (False, True):
        task, robot = TaskModel(reach_env), SimRobot(reach_env.model, realtime=False)
        policy = GoalPolicy(task, reach_env)
        ctl = Controller(robot, task, policy, SafetyChecker(reach_env), NoShaping(reach_env.action_size),
                         ControllerConfig(realtime=True, warm=warm))
        seen = []
        ctl.policy = lambda obs, policy=policy, seen=seen: seen.append(obs.copy()) or policy(obs)
        episode = _play(ctl, robot, open_scenes[0], policy)
        runs[warm] = (episode, len(seen), robot.trace().command)
        if warm:  # each warming call repeats the observation before it
            assert sum(np.array_equal(a, b) for a, b in zip(seen, seen[1:])) > episode.steps // 2
    (plain, n_plain, cmd_plain), (warmed, n_warmed, cmd_warmed) = runs[False], runs[True]
    assert n_warmed > n_plain
    assert warmed.outcome == plain.outcome == "success"
    assert [e.kind for e in warmed.events] == [e.kind for e in plain.events]
    np.testing.assert_array_equal(cmd_warmed, cmd_plain)
