"""The safety filter on commands (`armjax.safety`)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import safety


def test_config_refuses_a_filter_that_cannot_hold():
    with pytest.raises(ValueError, match="the last must be 0.0"):
        safety.SafetyConfig(fractions=(1.0, 0.5))


def test_safety_filter_never_commands_into_the_margin(obstacle_env):
    """Random full-scale commands for 40 steps in 64 obstacle scenes: through
    the filter, the commanded arm's margin to obstacles and table never falls
    below min(min_clearance, its previous value); without it, it does."""
    env, cfg = obstacle_env, safety.SafetyConfig(min_clearance=0.02)
    check = jax.vmap(safety.safety_filter(env, cfg))
    margin = jax.vmap(lambda s: env.collision_margin(s.physics.ctrl, s.info["obstacles"]))
    states = env.reset_batch(jax.random.split(jax.random.PRNGKey(3), 64))
    step = jax.vmap(env.step_episode)

    @functools.partial(jax.jit, static_argnums=2)
    def run(states, key, filtered):
        def body(s, k):
            a = jax.random.choice(k, jnp.asarray([-1.0, 1.0]), (64, env.action_size))
            if filtered:
                a, flags = check(s, a)
            nxt = step(s, a)
            return nxt, (margin(s), margin(nxt))
        return jax.lax.scan(body, states, jax.random.split(key, 40))[1]

    key = jax.random.PRNGKey(4)
    before, after = run(states, key, True)
    assert bool(jnp.all(after >= jnp.minimum(cfg.min_clearance, before) - 1e-6))
    before, after = run(states, key, False)
    assert bool(jnp.any(after < jnp.minimum(cfg.min_clearance, before) - 1e-6))


def test_safety_filter_holds_on_nonfinite_and_passes_clear_commands(obstacle_env):
    env = obstacle_env
    check = safety.safety_filter(env, safety.SafetyConfig(min_clearance=0.0))
    state = jax.tree.map(lambda x: x[0], env.reset_batch(jax.random.split(jax.random.PRNGKey(0), 1)))
    a, flags = check(state, jnp.full(env.action_size, jnp.nan))
    assert bool(flags["nonfinite"]) and np.array_equal(np.asarray(a), np.zeros(env.action_size))
    # no obstacles anywhere near (all slots off): any command passes whole
    far = state.replace(info={**state.info, "obstacles": {**state.info["obstacles"],
                                                          "active": jnp.zeros_like(state.info["obstacles"]["active"])}})
    cmd = jnp.full(env.action_size, 0.3)
    a, flags = check(far, cmd)
    assert float(flags["fraction"]) == 1.0 and np.allclose(np.asarray(a), 0.3)
