"""ONNX export of trained policies."""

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
    assert np.abs(deploy.export._jax_actions(run, obs)).max() == 1.0


@pytest.mark.parametrize("space_name", ["joint_steps", "flat_discrete", "multi_discrete"])
def test_onnx_discrete_policy_matches_jax(obstacle_env, tmp_path, space_name):
    """The arg-max action decoded to joint commands: identical to JAX's, and
    more than one distinct command over the batch (the lookup is exercised)."""
    obs = np.random.default_rng(2).normal(size=(256, obstacle_env.observation_size)).astype(np.float32) * 3
    # a louder head than the untrained 0.01 scale: no near-ties for float32 rounding to flip
    run = _run(obstacle_env, space_name, head_scale=300.0)
    path = deploy.export_onnx(run, tmp_path / "policy.onnx")
    assert deploy.onnx_gap(run, path, obs) == 0.0
    want = deploy.export._jax_actions(run, obs)
    assert want.shape == (256, obstacle_env.action_size) and len(np.unique(want, axis=0)) > 1


def test_export_refuses_what_it_cannot_express(obstacle_env, tmp_path):
    with pytest.raises(ValueError, match="action_space='h_ppo' cannot be exported to ONNX; exportable: continuous"):
        deploy.export_onnx(_run(obstacle_env, "h_ppo"), tmp_path / "x.onnx")
    with pytest.raises(ValueError, match="ppo.activation='gelu' cannot be exported"):
        deploy.export_onnx(_run(obstacle_env, "continuous", "gelu"), tmp_path / "x.onnx")
