"""RRT* + B-spline planning in joint space, checked against the env's own collision margin."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import planning, scenes


def test_bspline_is_clamped_and_stays_in_the_hull():
    control = np.array([[0.0, 0.0], [1.0, 2.0], [2.0, -1.0], [3.0, 0.5], [4.0, 0.0]])
    curve = planning.bspline(control, 101)
    assert np.allclose(curve[0], control[0]) and np.allclose(curve[-1], control[-1], atol=1e-9)
    assert (curve.min(0) >= control.min(0) - 1e-12).all() and (curve.max(0) <= control.max(0) + 1e-12).all()
    # a straight control polygon gives a straight curve
    line = planning.bspline(np.linspace([0.0, 0.0], [1.0, 2.0], 6), 50)
    assert np.allclose(line[:, 1], 2 * line[:, 0])


def test_planned_path_clears_a_scene_the_straight_line_does_not(obstacle_env):
    env, config = obstacle_env, planning.PlannerConfig()
    held = scenes.scene_set(env, 16)
    margin = jax.jit(jax.vmap(env.collision_margin, in_axes=(0, None)))

    def lowest(path, obstacles):
        return float(jnp.min(margin(jnp.asarray(path, jnp.float32), obstacles)))

    for i in range(16):  # the first scene where going straight would come too close
        state = jax.tree.map(lambda x: x[i], held)
        start, goal = np.asarray(state.physics.ctrl), np.asarray(state.info["goal_qpos"])
        if lowest(np.linspace(start, goal, 200), state.info["obstacles"]) < config.margin:
            break
    else:
        pytest.fail("no held-out scene among 16 blocks the straight joint-space line")
    plan = planning.plan_path(env, state, config)
    assert plan.found and plan.smoothed
    assert np.allclose(plan.path[0], start, atol=1e-6) and np.allclose(plan.path[-1], goal, atol=1e-6)
    steps = np.linalg.norm(np.diff(plan.path, axis=0), axis=1)
    assert steps.max() <= config.resolution + 1e-6
    assert lowest(plan.path, state.info["obstacles"]) >= config.margin

    actions = planning.follow(env, state, plan.path, speed=0.5)
    assert np.abs(actions).max() <= 0.5 + 1e-6
    step_size = np.asarray(env.config.velocity_limits) * env.config.ctrl_dt
    assert np.allclose(start + actions.sum(0) * step_size, goal, atol=1e-5)  # the targets end at the goal


def test_bad_planner_options_are_errors():
    with pytest.raises(ValueError, match="step=0"):
        planning.PlannerConfig(step=0)
    with pytest.raises(ValueError, match="goal_bias=1.0"):
        planning.PlannerConfig(goal_bias=1.0)
