"""The planner-guided stack: scene banks from Cartesian targets, played by
the tracking task (its env: tests/test_env_track.py)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import envs
from armjax.cli.plan import main as plan_main
from armjax.planning import CheckConfig, Checker, bank as banks, stack
from armjax.planning.__main__ import translate
from armjax.planning.bank import plan_bank

SCENES = 4  # the `planned` fixture's (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("planned")  # one worker plans them


def test_bank_plans_clear_trajectories_to_the_cartesian_targets(planned):
    env, scenes, bank, stats, _ = planned
    assert stats.planned.all() and stats.reachable.all()
    np.testing.assert_allclose(bank["path"][:, 0], np.asarray(scenes.physics.ctrl), atol=1e-6)
    for i in range(SCENES):
        end = bank["path"][i, bank["length"][i] - 1]
        ee = np.asarray(env.chain.ee_pos(jnp.asarray(end)))
        assert np.linalg.norm(ee - bank["target"][i]) <= 1e-3  # IK's tolerance, from the target alone
        obstacles = jax.tree.map(lambda x: x[i], scenes.info["obstacles"])
        # the planner's margin less the float32 of the stored targets
        checker = Checker(env, obstacles, CheckConfig(margin=0.019))
        assert checker.free(np.asarray(bank["path"][i], np.float64)).all()
    # a scene's trajectory is held at its end: the rows past `length` repeat it
    i = int(np.argmin(bank["length"]))
    assert (bank["path"][i, bank["length"][i]:] == bank["path"][i, bank["length"][i] - 1]).all()


def test_planning_over_worker_processes_gives_the_same_bank(planned, plan_config):
    env, scenes, bank, stats, _ = planned
    again, stats2 = plan_bank(env, scenes, plan_config, progress=False, workers=2)
    for k in ("start", "goal_qpos", "path", "length"):
        np.testing.assert_array_equal(again[k], bank[k], err_msg=k)
    np.testing.assert_array_equal(stats2.planned, stats.planned)
    with pytest.raises(ValueError, match="workers=0"):
        plan_bank(env, scenes, progress=False, workers=0)


def _starts(env):
    """The first state of each bank scene, in order."""
    return jax.vmap(lambda k, i: env.reset(k, None, i))(jax.random.split(jax.random.PRNGKey(0), SCENES),
                                                        jnp.arange(SCENES))

def test_the_tracking_task_plays_the_bank_and_the_replayed_plan_reaches(planned):
    env, _, bank, _, path = planned
    # the plan replayed as actions: without the preset's feed-forward, which would add it twice
    tracking = envs.make("arm_track", track={"bank": str(path), "feedforward": False, "fade": None})
    layout = tracking.observation_layout
    assert layout["plan"].stop - layout["plan"].start == 6 * len(tracking.config.track.lookahead)
    assert layout["plan_left"].stop == tracking.observation_size
    states = _starts(tracking)
    np.testing.assert_array_equal(np.asarray(states.physics.qpos), bank["start"])
    # the plan's own increments: the first plan feature of every scene is that action
    feature = np.asarray(states.obs[:, layout["plan"].start: layout["plan"].start + 6])
    np.testing.assert_allclose(feature, np.clip(np.diff(bank["path"][:, :2], axis=1)[:, 0]
                                                / np.asarray(tracking.step_size), -2, 2), atol=1e-5)
    result = stack.play(tracking, stack.open_loop(tracking, bank), states)
    assert result["collision_rate"] == 0.0 and result["success_rate"] >= 0.75
    assert 0 < result["path_joint_rad_p50"] < 2 * np.linalg.norm(bank["path"][:, -1] - bank["start"], axis=1).max()


def test_a_push_moves_the_joints_and_their_targets_once(planned):
    env, scenes, bank, _, _ = planned
    pushed = stack.Pushed(env, at=3, delta=np.array([0.0, 0.1, -0.1, 0.0, 0.0, 0.0]))
    state = jax.tree.map(lambda x: x[0], scenes)
    step, hold = jax.jit(pushed.step_episode), jnp.zeros(6)
    for _ in range(5):
        before = state
        state = step(state, hold)
        # the push moves the arm; its targets follow it there (an action of 0 holds them)
        moved = np.asarray(state.physics.ctrl - before.physics.qpos)
        if int(before.info["step"]) == 3:
            np.testing.assert_allclose(moved, [0, 0.1, -0.1, 0, 0, 0], atol=1e-6)
        else:
            np.testing.assert_array_equal(np.asarray(state.physics.ctrl), np.asarray(before.physics.ctrl))
    assert int(state.info["step"]) == 5


@pytest.mark.parametrize("argv, message", [
    ([], "choose a command, bank or run"),
    (["plot"], "unknown command 'plot'; choose a command, bank or run"),
    (["bank"], "the following arguments are required: -o/--output"),
    (["bank", "-o", "b.npz", "planning.workers"], "'planning.workers' is not a key=value override"),
    (["run", "runs/x", "--video-episodes", "0"], "--video-episodes=0: must be >= 1"),
    (["bank", "-o", "b.npz", "planning.scenes=0"], "planning.scenes=0: must be >= 1"),
    (["bank", "-o", "b.npz", "planning.ompl.planner=Dijkstra"], "planning.ompl.planner='Dijkstra'; choose one of"),
    (["bank", "-o", "b.npz", "planning.timing.acceleration=0"], "planning.timing.acceleration=0.0: must be > 0"),
    (["bank", "-o", "b.npz", "planning.scene_seed=7000001"], "planning.scene_seed=7000001 is the held-out"),
    (["bank", "-o", "b.npz", "planning.nope=1"], "unknown option planning.nope"),
    (["run", "runs/x", "env=arm_reach_nowhere"], "env=arm_reach_nowhere"),
    (["run", "runs/x", "planning.workers=0"], "planning.workers=0: must be >= 1"),
    (["run", "/nonexistent/run"], "/nonexistent/run"),
])
def test_bad_plan_arguments_are_one_clear_error(argv, message, capsys):
    assert plan_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1 and message in err, err


def test_planning_overrides_reach_the_planner(planned, tmp_path, monkeypatch, capsys):
    """`python -m armjax plan bank` with planning.* set plans the `planned`
    fixture's scenes (its seed and count, so its compiled programs serve)
    with them: at half the acceleration each trajectory takes longer."""
    _, _, bank, stats, _ = planned
    seen = []

    def spy(env, scene, ompl, goals, spline, timing):
        seen.append((env.config.name, ompl, timing))
        return real(env, scene, ompl, goals, spline, timing)

    real = banks.plan_trajectory
    monkeypatch.setattr(banks, "plan_trajectory", spy)
    path = tmp_path / "bank.npz"
    argv = ["bank", "-o", str(path), f"planning.scenes={SCENES}", "planning.ompl.time_limit=60",
            "planning.timing.acceleration=4"]
    assert plan_main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["env"], summary["seed"], summary["scenes"]) == (stack.HELD_OUT_TASK, 1, SCENES)
    assert [(name, ompl.time_limit, timing.acceleration) for name, ompl, timing in seen] == [
        (stack.HELD_OUT_TASK, 60.0, 4.0)] * SCENES
    slow = np.load(path)
    assert stats.planned.all() and len(slow["start"]) == SCENES
    np.testing.assert_array_equal(slow["start"], bank["start"])
    assert (slow["length"] > bank["length"]).all()


def test_the_old_command_line_becomes_the_new_one():
    assert translate(["bank", "--env", "arm_reach_obstacles_workspace", "-o", "b.npz", "--scenes", "64",
                      "--workers", "2"]) == ["bank", "env=arm_reach_obstacles_workspace", "-o", "b.npz",
                                             "planning.scenes=64", "planning.workers=2"]
    assert translate(["run", "runs/x", "--task", "t", "--acceleration", "4", "--hard", "--json", "o.json"]) == [
        "run", "runs/x", "env=t", "planning.timing.acceleration=4", "planning.hard=true", "--json", "o.json"]
