"""ONNX export of trained policies and the safety filter on commands."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import deploy, spaces
from armjax.normalize import RunningStats
from armjax.ppo import PPOConfig, make_train
from armjax.artifacts import Run


def _run(env, space_name="continuous", activation="tanh", hidden=(32, 16), seed=0, head_scale=1.0):
    """A Run of an untrained policy with a non-trivial normalizer (no training needed)."""
    space = spaces.make(space_name, env)
    trainer = make_train(env, space, PPOConfig(hidden=hidden, activation=activation))
    params = trainer.network.init(jax.random.PRNGKey(seed), jnp.zeros((1, env.observation_size)))
    if head_scale != 1.0:
        head = params["params"]["policy_head"]
        params["params"]["policy_head"] = {**head, "Dense_0": jax.tree.map(lambda x: x * head_scale, head["Dense_0"])}
    rng = np.random.default_rng(seed)
    n = env.observation_size
    stats = RunningStats(count=jnp.asarray(500.0), mean=jnp.asarray(rng.normal(size=n), jnp.float32),
                         m2=jnp.asarray(500.0 * rng.uniform(0.01, 4.0, size=n), jnp.float32))
    cfg = {"env": {"name": "arm_reach_obstacles"}}
    return Run(cfg, env, space, trainer, None, params, stats, None)


@pytest.mark.parametrize("space_name, activation", [
    ("continuous", "tanh"), ("continuous_tanh", "tanh"), ("continuous", "relu"), ("continuous", "silu"),
    ("continuous", "elu"),
])
def test_onnx_policy_matches_jax(obstacle_env, tmp_path, space_name, activation):
    obs = np.random.default_rng(1).normal(size=(256, obstacle_env.observation_size)).astype(np.float32) * 3
    run = _run(obstacle_env, space_name, activation)
    path = deploy.export_onnx(run, tmp_path / "policy.onnx")
    assert deploy.onnx_gap(run, path, obs) < 1e-5
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert meta["action_space"] == space_name and int(meta["observation_size"]) == obstacle_env.observation_size
    # a head whose outputs reach far past ±1: clipped in both, as the env would
    run = _run(obstacle_env, space_name, activation, head_scale=1000.0)
    path = deploy.export_onnx(run, tmp_path / "loud.onnx")
    assert deploy.onnx_gap(run, path, obs) < 1e-3
    assert np.abs(deploy._jax_actions(run, obs)).max() == 1.0


@pytest.mark.parametrize("space_name", ["joint_steps", "flat_discrete", "multi_discrete"])
def test_onnx_discrete_policy_matches_jax(obstacle_env, tmp_path, space_name):
    """The arg-max action decoded to joint commands: identical to JAX's, and
    more than one distinct command over the batch (the lookup is exercised)."""
    obs = np.random.default_rng(2).normal(size=(256, obstacle_env.observation_size)).astype(np.float32) * 3
    # a louder head than the untrained 0.01 scale: no near-ties for float32 rounding to flip
    run = _run(obstacle_env, space_name, head_scale=300.0)
    path = deploy.export_onnx(run, tmp_path / "policy.onnx")
    assert deploy.onnx_gap(run, path, obs) == 0.0
    want = deploy._jax_actions(run, obs)
    assert want.shape == (256, obstacle_env.action_size) and len(np.unique(want, axis=0)) > 1


def test_export_refuses_what_it_cannot_express(obstacle_env, tmp_path):
    with pytest.raises(ValueError, match="action_space='h_ppo' cannot be exported to ONNX; exportable: continuous"):
        deploy.export_onnx(_run(obstacle_env, "h_ppo"), tmp_path / "x.onnx")
    with pytest.raises(ValueError, match="ppo.activation='gelu' cannot be exported"):
        deploy.export_onnx(_run(obstacle_env, "continuous", "gelu"), tmp_path / "x.onnx")
    with pytest.raises(ValueError, match="the last must be 0.0"):
        deploy.SafetyConfig(fractions=(1.0, 0.5))


def test_safety_filter_never_commands_into_the_margin(obstacle_env):
    """Random full-scale commands for 40 steps in 64 obstacle scenes: through
    the filter, the commanded arm's margin to obstacles and table never falls
    below min(min_clearance, its previous value); without it, it does."""
    env, cfg = obstacle_env, deploy.SafetyConfig(min_clearance=0.02)
    check = jax.vmap(deploy.safety_filter(env, cfg))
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
    check = deploy.safety_filter(env, deploy.SafetyConfig(min_clearance=0.0))
    state = jax.tree.map(lambda x: x[0], env.reset_batch(jax.random.split(jax.random.PRNGKey(0), 1)))
    a, flags = check(state, jnp.full(env.action_size, jnp.nan))
    assert bool(flags["nonfinite"]) and np.array_equal(np.asarray(a), np.zeros(env.action_size))
    # no obstacles anywhere near (all slots off): any command passes whole
    far = state.replace(info={**state.info, "obstacles": {**state.info["obstacles"],
                                                          "active": jnp.zeros_like(state.info["obstacles"]["active"])}})
    cmd = jnp.full(env.action_size, 0.3)
    a, flags = check(far, cmd)
    assert float(flags["fraction"]) == 1.0 and np.allclose(np.asarray(a), 0.3)
