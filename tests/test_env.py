"""The reach environments: API, determinism, rewards, collisions, bad input."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from armjax import envs
from armjax.envs.base import vector_step


def _batch_reset(env, n, seed=0):
    return env.reset_batch(jax.random.split(jax.random.PRNGKey(seed), n))


def test_reset_and_step_shapes_and_dtypes(reach_env, obstacle_env):
    # the obstacle task adds 8 features per obstacle slot, 4 more and one clearance per link capsule
    for env, size in ((reach_env, 28), (obstacle_env, 28 + 28 + 6)):
        assert env.observation_size == size
        s = _batch_reset(env, 5)
        assert s.obs.shape == (5, size) and s.obs.dtype == jnp.float32
        s = jax.jit(jax.vmap(env.step))(s, jnp.zeros((5, env.action_size)))
        assert s.obs.shape == (5, size) and s.obs.dtype == jnp.float32
        for x in (s.reward, s.done, s.truncation):
            assert x.shape == (5,) and x.dtype == jnp.float32
        assert s.physics.qpos.shape == (5, 6)
        assert np.isfinite(np.asarray(s.obs)).all()


def test_target_fine_scale_adds_the_centimetre_scale_target_vector():
    env = envs.make("arm_reach", physics="mujoco", target_fine_scale=0.05)
    assert env.observation_size == 28 + 3
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    ee = env.chain.ee_pos(s.physics.qpos)
    s = s.replace(info={**s.info, "target": ee + jnp.array([0.01, -0.03, 0.2])})
    out = jax.jit(env.step_episode)(s, jnp.zeros(6))
    to_target = out.info["target"] - env.chain.ee_pos(out.physics.qpos)
    np.testing.assert_allclose(out.obs[28:], np.tanh(np.asarray(to_target) / 0.05), atol=1e-6)
    with pytest.raises(ValueError, match="target_fine_scale"):
        envs.make("arm_reach", physics="mujoco", target_fine_scale=-1.0)


def test_reset_batch_is_vmapped_reset_compiled_once(reach_env):
    keys = jax.random.split(jax.random.PRNGKey(4), 3)
    ref = jax.jit(jax.vmap(reach_env.reset))(keys)
    got = reach_env.reset_batch(keys)
    compiled = reach_env._reset_batch._cache_size()  # other tests share the env
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref)):
        np.testing.assert_array_equal(a, b)
    reach_env.reset_batch(jax.random.split(jax.random.PRNGKey(5), 3))
    assert reach_env._reset_batch._cache_size() == compiled


def test_same_key_same_trajectory(obstacle_env):
    env = obstacle_env

    def roll(key):
        s = jax.vmap(env.reset)(jax.random.split(key, 8))

        def body(s, k):
            a = jax.random.uniform(k, (8, 6), minval=-1, maxval=1)
            s = jax.vmap(env.step)(s, a)
            return s, (s.obs, s.reward)

        return jax.lax.scan(body, s, jax.random.split(key, 30))[1]

    f = jax.jit(roll)
    a, b = f(jax.random.PRNGKey(3)), f(jax.random.PRNGKey(3))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    c = f(jax.random.PRNGKey(4))
    assert not np.array_equal(a[0], c[0])


def test_vector_step_equals_vmapped_step(reach_env):
    env = reach_env
    n = 64
    s0 = _batch_reset(env, n)
    # short episodes so that many end, some steps beyond the compact budget
    s0 = s0.replace(info={**s0.info, "step": jnp.arange(n, dtype=jnp.int32) % 7 + 93})

    def roll(stepper):
        def f(s):
            def body(s, k):
                a = jax.random.uniform(k, (n, 6), minval=-1, maxval=1)
                s = stepper(s, a)
                return s, (s.obs, s.done, s.info["final_obs"])

            return jax.lax.scan(body, s, jax.random.split(jax.random.PRNGKey(1), 20))

        return jax.jit(f)(s0)

    a = roll(jax.vmap(env.step))
    b = roll(lambda s, act: vector_step(env, s, act, max_resets=4))
    assert float(a[1][1].sum()) > 4  # some steps ended more episodes than the budget
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y)


def _ee_mujoco(env, qpos):
    d = mujoco.MjData(env.model)
    d.qpos[:] = np.asarray(qpos, np.float64)
    mujoco.mj_kinematics(env.model, d)
    return d.site("ee_site").xpos.copy()


def test_reward_terms_match_a_hand_computation(reach_env):
    env = reach_env
    s = jax.jit(env.reset)(jax.random.PRNGKey(5))
    prev = jnp.array([0.2, -0.1, 0.0, 0.3, 0.0, -0.5])
    s = s.replace(info={**s.info, "prev_action": prev})
    action = jnp.array([0.5, -2.0, 0.1, 0.0, 1.0, jnp.nan])
    out = jax.jit(env.step_episode)(s, action)
    applied = np.array([0.5, -1.0, 0.1, 0.0, 1.0, 0.0])  # clipped, NaN → 0
    np.testing.assert_allclose(out.info["prev_action"], applied)
    np.testing.assert_allclose(
        out.physics.ctrl, np.clip(np.asarray(s.physics.ctrl) + applied * np.array(env.step_size), -3.05, 3.05), atol=1e-6
    )
    d = np.linalg.norm(_ee_mujoco(env, out.physics.qpos) - np.asarray(s.info["target"]))
    u = (np.asarray(out.physics.qpos) + 3.05) / 6.1
    expected = {
        "distance": -2.0 * d,
        "success": 10.0 * float(d < 0.02),
        "collision": 0.0,
        "action_rate": -0.1 * np.linalg.norm(applied - np.asarray(prev)),
        "joint_limit": -0.5 * float((np.abs(2 * u - 1) > 0.95).sum()),
    }
    for k, v in expected.items():
        assert float(out.metrics[f"reward/{k}"]) == pytest.approx(v, abs=1e-4), k
    assert float(out.reward) == pytest.approx(sum(expected.values()), abs=1e-4)
    assert float(out.metrics["nan_actions"]) == 1.0


def test_joint_limit_term_counts_joints_near_their_limits(reach_env):
    env = reach_env
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    q = jnp.array([3.0, 0.1, 1.6, -0.13, -3.0, 0.0])  # joints 1 and 5 beyond 95%
    s = s.replace(physics=s.physics.replace(qpos=q, ctrl=q))
    out = jax.jit(env.step_episode)(s, jnp.zeros(6))
    assert float(out.metrics["reward/joint_limit"]) == pytest.approx(-1.0)


def test_success_ends_the_episode_with_the_bonus(reach_env):
    env = reach_env
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    ee = jnp.asarray(_ee_mujoco(env, s.physics.qpos), jnp.float32)
    s = s.replace(info={**s.info, "target": ee})
    out = jax.jit(env.step_episode)(s, jnp.zeros(6))
    assert float(out.metrics["success"]) == 1.0
    assert float(out.done) == 1.0 and float(out.truncation) == 0.0
    assert float(out.metrics["reward/success"]) == 10.0


def test_time_limit_is_a_truncation(reach_env):
    env = reach_env
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    s = s.replace(info={**s.info, "step": jnp.asarray(env.config.episode_length - 1, jnp.int32)})
    out = jax.jit(env.step)(s, jnp.zeros(6))
    assert float(out.done) == 1.0 and float(out.truncation) == 1.0
    # auto-reset: a fresh episode, and the last observation kept for bootstrapping
    assert int(out.info["step"]) == 0
    assert not np.array_equal(out.obs, out.info["final_obs"])


def test_table_collision(reach_env):
    env = reach_env
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    down = jnp.array([0.0, 1.9, 0.5, 0.0, -1.57, 0.0])  # upper arm folded into the table
    s = s.replace(physics=s.physics.replace(qpos=down, ctrl=down))
    out = jax.jit(env.step_episode)(s, jnp.zeros(6))
    assert float(out.metrics["collision"]) == 1.0


def test_bad_actions_are_contained(reach_env):
    env = reach_env
    s = _batch_reset(env, 4)
    a = jnp.array([[jnp.nan] * 6, [jnp.inf] * 6, [5.0] * 6, [-5.0] * 6])
    out = jax.jit(jax.vmap(env.step))(s, a)
    assert np.isfinite(np.asarray(out.obs)).all()
    np.testing.assert_array_equal(out.metrics["nan_actions"], [1, 1, 0, 0])
    np.testing.assert_allclose(out.physics.ctrl[2] - s.physics.ctrl[2], env.step_size, atol=1e-6)


def test_physics_divergence_resets_only_that_env(reach_env):
    env = reach_env
    s = _batch_reset(env, 3)
    bad_qvel = s.physics.qvel.at[1].set(jnp.nan)
    s = s.replace(physics=s.physics.replace(qvel=bad_qvel))
    out = jax.jit(jax.vmap(env.step))(s, jnp.zeros((3, 6)))
    np.testing.assert_array_equal(out.metrics["physics_resets"], [0, 1, 0])
    np.testing.assert_array_equal(out.done, [0, 1, 0])
    assert np.isfinite(np.asarray(out.obs)).all() and np.isfinite(np.asarray(out.reward)).all()
    assert np.isfinite(np.asarray(out.physics.qvel)).all()


def test_registry_errors_name_the_choices():
    with pytest.raises(ValueError, match=r"unknown environment 'arm_push'.*arm_reach.*arm_reach_obstacles"):
        envs.make("arm_push")
    with pytest.raises(ValueError, match=r"unknown .*option\(s\) \['episode_len'\].*episode_length"):
        envs.make("arm_reach", episode_len=10)
    with pytest.raises(ValueError, match="target_region='moon'"):
        envs.make("arm_reach", target_region="moon")
    with pytest.raises(ValueError, match="unknown reward terms"):
        envs.make("arm_reach", reward_scales={"speed": 1.0})
