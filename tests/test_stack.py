"""The planner-guided stack: scene banks from Cartesian targets, played by
the tracking task (its env: tests/test_env_track.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import envs
from armjax.planning import CheckConfig, Checker, stack
from armjax.planning.__main__ import main as planning_main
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




def test_bad_planning_arguments_are_clear_errors(tmp_path, capsys):
    assert planning_main(["bank", "-o", str(tmp_path / "b.npz"), "--scenes", "0"]) == 2
    assert "--scenes=0: must be >= 1" in capsys.readouterr().err
    assert planning_main(["bank", "-o", str(tmp_path / "b.npz"), "--planner", "Dijkstra"]) == 2
    assert "planner='Dijkstra'" in capsys.readouterr().err
    assert planning_main(["run", str(tmp_path), "--task", "arm_reach_nowhere"]) == 2
    assert "unknown environment 'arm_reach_nowhere'" in capsys.readouterr().err
    assert planning_main(["bank", "-o", str(tmp_path / "b.npz"), "--acceleration", "0"]) == 2
    assert "acceleration=0.0: must be > 0" in capsys.readouterr().err
    assert planning_main(["run", str(tmp_path), "--workers", "0"]) == 2
    assert "--workers=0: must be >= 1" in capsys.readouterr().err
