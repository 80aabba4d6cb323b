"""Batched IK: goals within 1 mm and collision-free, unreachable targets reported as such."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import scenes
from armjax.planning import IKConfig, IKOutcome, solve_ik

HELD = 22  # held-out scenes; their targets are reachable by construction
# past every link's reach, and below the table top in front of the arm
FAR, UNDER_TABLE = [0.0, 0.0, 3.0], [0.4, 0.0, -0.05]
CONFIG = IKConfig(restarts=16, solutions=4)  # few restarts: one small compile


def _twice_more(x):
    """Scene 0's entry appended twice: the unreachable targets' obstacles and start."""
    return jnp.concatenate([x, jnp.stack([x[0], x[0]])])


@pytest.fixture(scope="module")
def problem(obstacle_env):
    """Held-out targets, then the two unreachable ones."""
    held = scenes.scene_set(obstacle_env, HELD)
    targets = jnp.concatenate([held.info["target"], jnp.asarray([FAR, UNDER_TABLE], jnp.float32)])
    return targets, jax.tree.map(_twice_more, held.info["obstacles"]), _twice_more(held.physics.ctrl)


@pytest.fixture(scope="module")
def result(obstacle_env, problem):
    return jax.device_get(solve_ik(obstacle_env, *problem, config=CONFIG, key=jax.random.PRNGKey(0)))


@pytest.fixture(scope="module")
def checks(obstacle_env, problem, result):
    """The env's own end-effector position, world and self clearance of every
    returned configuration (targets, solutions), independent of the solver's fields."""
    env = obstacle_env

    def one(q, obs):
        return env.chain.ee_pos(q), env.collision_margin(q, obs), env.self_clearance(q)

    per_target = jax.vmap(jax.vmap(one, in_axes=(0, None)))
    return jax.device_get(jax.jit(per_target)(jnp.nan_to_num(result.qpos), problem[1]))


def _valid(result, i):
    return np.asarray(result.qpos[i][result.valid[i]])


def test_held_out_targets_are_reached_within_a_millimetre(obstacle_env, problem, result, checks):
    targets = np.asarray(problem[0])
    assert result.reachable[:HELD].all() and (result.outcome[:HELD] == IKOutcome.REACHED).all()
    err = np.linalg.norm(checks[0] - targets[:, None], axis=-1)[result.valid]
    assert err.max() <= 1e-3 and np.allclose(err, result.error[result.valid], atol=1e-5)
    q = result.qpos[result.valid]
    assert (q >= np.asarray(obstacle_env.joint_low)).all() and (q <= np.asarray(obstacle_env.joint_high)).all()


def test_solutions_are_collision_free(result, checks):
    _, world, own = checks
    assert (world[result.valid] >= CONFIG.margin).all() and (own[result.valid] >= CONFIG.self_margin).all()
    # padding is NaN, never a usable configuration
    assert np.isnan(result.qpos[~result.valid]).all() and np.isfinite(result.qpos[result.valid]).all()


def test_unreachable_targets_are_reported_not_solved(result):
    far, under = HELD, HELD + 1
    assert result.outcome[far] == IKOutcome.OUT_OF_REACH and result.best_error[far] > 1.0
    # the arm reaches below the table top only through the table
    assert result.outcome[under] == IKOutcome.COLLIDING
    for i in (far, under):
        assert not result.reachable[i] and not result.valid[i].any() and np.isnan(result.goal[i]).all()


def test_solutions_are_distinct_and_nearest_the_start_first(problem, result):
    start = np.asarray(problem[2])
    assert (result.valid.sum(1)[:HELD] >= 2).any()  # restarts find more than one arm posture
    for i in range(HELD):
        q = _valid(result, i)
        dist = np.linalg.norm(q - start[i], axis=1)
        assert (np.diff(dist) >= 0).all()
        pair = np.linalg.norm(q[:, None] - q[None], axis=-1)[np.triu_indices(len(q), 1)]
        assert (pair >= CONFIG.distinct).all()
        # the valid entries lead, the padding trails
        assert not np.diff(result.valid[i].astype(int)).clip(0).any()


def test_a_fixed_key_gives_the_same_goals(obstacle_env, problem, result):
    again = jax.device_get(solve_ik(obstacle_env, *problem, config=CONFIG, key=jax.random.PRNGKey(0)))
    for a, b in zip(result, again):
        np.testing.assert_array_equal(a, b)


def test_bad_options_are_errors(obstacle_env):
    with pytest.raises(ValueError, match="planning.ik.restarts=0"):
        IKConfig(restarts=0)
    with pytest.raises(ValueError, match="planning.ik.tolerance=-0.001"):
        IKConfig(tolerance=-0.001)
    with pytest.raises(ValueError, match="planning.ik.solutions=9"):
        IKConfig(restarts=8, solutions=9)
    with pytest.raises(ValueError, match="obstacles"):
        solve_ik(obstacle_env, jnp.zeros(3), key=jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"\(4,\)"):
        solve_ik(obstacle_env, jnp.zeros(4), {}, key=jax.random.PRNGKey(0))
