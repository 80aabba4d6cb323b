"""The robot side's compiled paths (`armjax.deploy.kernels`, `clearance.command_clear`)
against the NumPy code they replaced: the same observations, bit for bit the
same commands, and the same safe targets and verdicts."""

import numpy as np
import pytest

from armjax import envs, safety, scenes
from armjax.deploy.observe import TaskModel, scenes_from_states


def _reference_frame(task: TaskModel, q, qvel, ctrl, prev_action, step) -> np.ndarray:
    """`TaskModel.observe`'s frame as it was written in NumPy, call by call."""
    c, r, at, m = task.config, task.radius, task.layout, task._measure(np.asarray(q, np.float64))
    frame = task._static.copy()
    to_target = task._scene.target - m.ee
    frame[at["qpos"]] = (np.asarray(q, np.float64)[: len(task.lo)] - task.mid) / task.half
    frame[at["qvel"]] = np.tanh(np.asarray(qvel, np.float64) / c.velocity_obs_scale)
    frame[at["ee"]], frame[at["to_target"]] = m.ee / r, to_target / r
    frame[at["distance"]] = np.sqrt(to_target @ to_target) / r
    frame[at["prev_action"]] = prev_action
    if c.target_fine_scale > 0:
        frame[at["to_target_fine"]] = np.tanh(to_target / c.target_fine_scale)
    if task._obstacle_obs:
        scale = c.clearance_obs_scale
        per_slot = m.link_slot.min(axis=0)
        nearest = int(np.argmin(per_slot))
        rel = task._centres - m.ee * task._used
        frame[at["obstacle_position"]], frame[at["nearest_obstacle"]] = rel.ravel() / r, rel[nearest] / r
        frame[at["clearance"]] = min(max(per_slot[nearest], 0.0), scale) / scale
        if task._link_obs:
            frame[at["link_clearance"]] = np.clip(m.link_slot.min(axis=1), 0.0, scale) / scale
    if task.tracking:
        plan = frame[at["plan"]].reshape(len(task.track.lookahead), -1)
        for row, k in zip(plan, task.track.lookahead):
            row[:] = np.clip((task._reference(step + k) - ctrl) / (k * task.step_size), -2.0, 2.0)
        frame[at["plan_left"]] = 1.0 - min(step, len(task._plan)) / max(len(task._plan), 1)
    return frame.astype(np.float32)


def _reference_command(task: TaskModel, ctrl, action, step) -> np.ndarray:
    """`TaskModel.command` as it was written in NumPy."""
    t, ctrl = task.track, np.asarray(ctrl, np.float64)
    applied = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
    if task.tracking and t.feedforward:
        share = t.residual if t.fade is None else \
            t.residual * np.clip((len(task._plan) - 1 + t.fade - step) / t.fade, 0.0, 1.0)
        feedforward = np.clip((task._reference(step + 1) - ctrl) / task.step_size, -1.0, 1.0)
        applied = np.clip(share * applied + feedforward, -1.0, 1.0)
    new = np.clip(ctrl + applied * task.step_size, task.lo, task.hi)
    if task.guard is not None:
        now, then = (float(task.geometry.measure(x, None).own) for x in (ctrl, new))
        if not (then >= task.guard or then >= now):
            return ctrl
    return new


def _walk(task: TaskModel, scene, steps: int, rng, scale: float = 1.0):
    """(q, qvel, ctrl, prev_action, action, step) along a random-action episode the targets lead."""
    q, ctrl, prev = np.array(scene.start, np.float64), np.array(scene.start, np.float64), np.zeros(len(task.lo))
    qvel = np.zeros_like(q)
    for step in range(steps):
        action = rng.uniform(-1.3 * scale, 1.3 * scale, len(task.lo))
        yield q, qvel, ctrl, prev, action, step
        new = task.command(ctrl, action, step)
        qvel, q = (new - q) / task.ctrl_dt * 0.6, q + 0.6 * (new - q)
        ctrl, prev = new, action


@pytest.mark.parametrize("name", ["arm_reach_obstacles", "arm_reach_obstacles_robust"])
def test_observation_and_command_match_the_numpy_code(name):
    env = envs.make(name, physics="mujoco")
    task, rng = TaskModel(env), np.random.default_rng(0)
    for scene in scenes_from_states(scenes.scene_set(env, 4)):
        assert task.start(scene) is None
        history = []
        for q, qvel, ctrl, prev, action, step in _walk(task, scene, 30, rng):
            task.judge(q, step)
            frame = _reference_frame(task, q, qvel, ctrl, prev, step)
            history = ([frame] + history)[: task.history] if history else [frame] * task.history
            np.testing.assert_allclose(task.observe(q, qvel, ctrl, prev, step), np.concatenate(history),
                                       rtol=0, atol=1e-6)
            np.testing.assert_array_equal(task.command(ctrl, action, step), _reference_command(task, ctrl, action,
                                                                                                step))


@pytest.mark.parametrize("feedforward", [False, True])
def test_tracking_observation_and_feedforward_match_the_numpy_code(track_env, feedforward):
    env = track_env if not feedforward else envs.make(
        "arm_track", physics="mujoco", track={"bank": str(track_env.config.track.bank), "feedforward": True,
                                              "fade": 3, "residual": 0.5})
    bank = env.bank
    plans = {i: np.asarray(bank.path[i, : int(bank.length[i])]) for i in range(bank.size)}
    task, rng = TaskModel(env, planner=lambda scene: plans[scene.index]), np.random.default_rng(1)
    scene_list = [scenes_from_states(scenes.scene_set(env, 2))[i] for i in range(2)]
    for i, scene in enumerate(scene_list):
        scene = type(scene)(scene.start, scene.target, scene.obstacles, scene.goal_qpos, i)
        assert task.start(scene) is None
        for q, qvel, ctrl, prev, action, step in _walk(task, scene, len(plans[i]) + 4, rng, 0.3):
            np.testing.assert_allclose(task.observe(q, qvel, ctrl, prev, step),
                                       _reference_frame(task, q, qvel, ctrl, prev, step), rtol=0, atol=1e-6)
            np.testing.assert_array_equal(task.command(ctrl, action, step), _reference_command(task, ctrl, action,
                                                                                                step))


@pytest.mark.parametrize("rules", [safety.SafetyRules(), safety.SafetyRules(on_clearance="hold", on_jump="scale")])
def test_the_checkers_one_call_path_agrees_with_every_rule_in_turn(obstacle_env, rules):
    """`SafetyChecker.check` (the compiled common case first) against `_rules`
    (every rule in turn, the path before it): commands that pass, that only
    rules 5-6 touch, that a joint rule clamps, non-finite ones."""
    checker, task = safety.SafetyChecker(obstacle_env, rules), TaskModel(obstacle_env)
    rng, codes = np.random.default_rng(2), set()
    for scene in scenes_from_states(scenes.scene_set(obstacle_env, 6)):
        task.start(scene)
        for q, qvel, ctrl, _, _, _ in _walk(task, scene, 20, rng):
            for spread in (0.2, 1.0, 3.0):
                target = ctrl + rng.normal(0, spread, len(ctrl)) * task.step_size
                if rng.uniform() < 0.05:
                    target[rng.integers(len(target))] = np.nan
                codes.add(checker._clear(q, qvel, ctrl, target, scene.obstacles))
                safe, verdict = checker.check(q, qvel, ctrl, target, scene.obstacles)
                want, expected = checker._rules(q, qvel, ctrl, np.array(target), scene.obstacles)
                np.testing.assert_array_equal(safe, want)
                assert (int(verdict.fired), int(verdict.first)) == (int(expected.fired), int(expected.first))
                if checker._clear(q, qvel, ctrl, target, scene.obstacles) == 1:
                    _assert_ladder_is_numpys(checker, ctrl, target, scene.obstacles)
    assert codes == {0, 1, 2}  # every path was taken


def _assert_ladder_is_numpys(checker, prev, x, obstacles):
    """Rules 5-6's compiled ladder against `safety._candidates/_keeps/_select` in NumPy."""
    lim, obs = checker.limits, checker._obstacles(obstacles)
    cands = safety._candidates(np, lim.fractions, prev, x)
    m = checker.margins(cands, obs)
    cur, fired = safety._select(np, safety._keeps(np, m, lim.thresholds), checker._holds)
    safe, got = checker._space_rules(prev, x, obstacles, m[:1])
    np.testing.assert_array_equal(safe, cands[cur])
    assert got == [bool(f) for f in fired]


def test_nothing_compiles_inside_the_loop(obstacle_env):
    """The compiled paths take one layout of arrays each, the one they are warmed
    on at construction: a float32 scene (the env's own) compiles nothing more."""
    from armjax import clearance
    from armjax.deploy import kernels

    checker, task = safety.SafetyChecker(obstacle_env), TaskModel(obstacle_env)
    entries = list(kernels._kernels()) + list(clearance.compiled()[3:])
    before = [len(k.signatures) for k in entries]
    rng = np.random.default_rng(3)
    for scene in scenes_from_states(scenes.scene_set(obstacle_env, 3)):
        assert scene.target.dtype == np.float32
        task.start(scene)
        for q, qvel, ctrl, prev, action, step in _walk(task, scene, 15, rng):
            task.judge(q, step)
            task.observe(q, qvel, ctrl, prev.astype(np.float32), step)
            checker.check(q, qvel, ctrl, task.command(ctrl, action.astype(np.float32), step), scene.obstacles)
    assert [len(k.signatures) for k in entries] == before
