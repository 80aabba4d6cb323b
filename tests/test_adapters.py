"""Gymnasium and Brax adapters: checker, equality with the armjax env, shapes."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import envs

N = 4


def test_gymnasium_single_env_passes_checker():
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("armjax.adapters.gymnasium")
    from gymnasium.utils.env_checker import check_env

    env = gym.make("armjax/ArmReach-v0", episode_length=20)
    with warnings.catch_warnings():
        # the observation box is unbounded by design; that is only a warning
        warnings.simplefilter("ignore", UserWarning)
        check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (env.unwrapped.env.observation_size,) and obs.dtype == np.float32
    ended = False
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert isinstance(reward, float) and {"success", "distance"} <= set(info)
        if terminated or truncated:
            ended = True
            break
    assert ended  # success, collision or the 20-step time limit


def test_gymnasium_obstacles_id_registered():
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("armjax.adapters.gymnasium")
    assert "armjax/ArmReachObstacles-v0" in gym.registry
    assert gym.spec("armjax/ArmReachObstacles-v0").kwargs["env_name"] == "arm_reach_obstacles"


def test_vector_env_matches_armjax_env():
    gym = pytest.importorskip("gymnasium")
    ag = pytest.importorskip("armjax.adapters.gymnasium")
    from gymnasium.vector import AutoresetMode

    # a short time limit so auto-reset happens within the few steps compared
    vec = gym.make_vec(
        "armjax/ArmReach-v0", num_envs=N, vectorization_mode="vector_entry_point", episode_length=3
    )
    assert isinstance(vec, ag.ArmReachVectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    env = envs.make("arm_reach", physics="mujoco", episode_length=3)
    ref = env.reset_batch(jax.random.split(jax.random.PRNGKey(7), N))
    ref_step = jax.jit(jax.vmap(env.step))

    obs, _ = vec.reset(seed=7)
    np.testing.assert_array_equal(obs, np.asarray(ref.obs))
    rng = np.random.default_rng(0)
    for t in range(5):
        a = rng.uniform(-1, 1, (N, env.action_size)).astype(np.float32)
        obs, reward, terminated, truncated, info = vec.step(a)
        ref = ref_step(ref, jnp.asarray(a))
        np.testing.assert_allclose(obs, np.asarray(ref.obs), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(reward, np.asarray(ref.reward), rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(terminated | truncated, np.asarray(ref.done) > 0)
        np.testing.assert_array_equal(truncated, np.asarray(ref.truncation) > 0)
        if t == 2:  # the time limit: every episode ends here
            assert info["_final_obs"].all()
            final = np.stack(list(info["final_obs"]))
            np.testing.assert_allclose(final, np.asarray(ref.info["final_obs"]), atol=1e-6)
    vec.close()


def _check_brax(physics: str, steps: int):
    pytest.importorskip("brax")
    from brax.envs.wrappers import training as brax_training
    from armjax.adapters.brax import BraxReach

    env = BraxReach("arm_reach", physics=physics)
    assert env.backend == physics
    wrapped = brax_training.wrap(env, episode_length=5, action_repeat=1)
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), N))
    assert state.obs.shape == (N, env.observation_size)
    assert state.reward.shape == state.done.shape == (N,)
    step = jax.jit(wrapped.step)
    for _ in range(steps):
        state = step(state, jnp.zeros((N, env.action_size)))
    assert state.obs.shape == (N, env.observation_size)
    assert np.isfinite(np.asarray(state.obs)).all()
    assert set(state.metrics) >= {"success", "distance"}
    return state


def test_brax_adapter_shapes_and_time_limit():
    state = _check_brax("mujoco", 5)
    # Brax's EpisodeWrapper ended every episode at its 5-step limit
    assert (np.asarray(state.done) > 0).all()
    assert (np.asarray(state.info["truncation"]) > 0).all()
    # and armjax's own time limit is out of the way
    assert (np.asarray(state.pipeline_state.truncation) == 0).all()


@pytest.mark.mjx
def test_brax_adapter_mjx_step():
    _check_brax("mjx", 1)
