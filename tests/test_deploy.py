"""Export of trained policies: every action space as ONNX and as NumPy, each checked against JAX."""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import deploy, scenes, spaces
from armjax.artifacts import Run
from armjax.cli import deploy as deploy_cli
from armjax.config import TrainConfig
from armjax.deploy import export, numpy_policy
from armjax.normalize import RunningStats
from armjax.ppo import PPOConfig, make_train

def _random_params(network, size: int, seed: int, head_gain: float) -> dict:
    """Parameters of the network's shapes, drawn at random: kernels N(0, 1/fan_in), so
    logits and means are O(1) (no near-ties for float32 rounding to flip, and
    continuous outputs both inside and past the clip); the policy head's
    times `head_gain`. (Flax's orthogonal init costs seconds a network here.)"""
    shapes = jax.eval_shape(network.init, jax.random.PRNGKey(0), jnp.zeros((1, size)))
    leaves, tree = jax.tree_util.tree_flatten_with_path(shapes)
    rng = np.random.default_rng(seed)

    def draw(path, leaf):
        gain = head_gain if "policy_head" in jax.tree_util.keystr(path) else 1.0
        fan_in = leaf.shape[-2] if len(leaf.shape) >= 2 else 10.0
        x = rng.normal(size=leaf.shape) * gain / np.sqrt(fan_in)
        return jnp.asarray(x, jnp.float32)

    return jax.tree_util.tree_unflatten(tree, [draw(p, x) for p, x in leaves])


def _run(env, space_name="continuous", activation="tanh", hidden=(32, 16), seed=0, head_gain=1.0):
    """A Run of a random-parameter policy with a non-trivial normalizer (no training needed)."""
    space = spaces.make(space_name, env)
    trainer = make_train(env, space, PPOConfig(hidden=hidden, activation=activation))
    params = _random_params(trainer.network, env.observation_size, seed, head_gain)
    rng = np.random.default_rng(seed)
    n = env.observation_size
    stats = RunningStats(count=jnp.asarray(500.0), mean=jnp.asarray(rng.normal(size=n), jnp.float32),
                         m2=jnp.asarray(500.0 * rng.uniform(0.01, 4.0, size=n), jnp.float32))
    return Run(TrainConfig(env=env.config), env, space, trainer, None, params, stats, None)


@pytest.fixture(scope="module")
def space_run(obstacle_env):
    """Each space's run, built once for the module."""
    cache = {}

    def get(name: str) -> Run:
        if name not in cache:
            cache[name] = _run(obstacle_env, name)
        return cache[name]

    return get


@pytest.fixture(scope="module")
def observations(obstacle_env):
    """Random observations (joint angles past their ranges too) and held-out scenes' first ones."""
    noise = np.random.default_rng(1).normal(size=(256, obstacle_env.observation_size)).astype(np.float32) * 3
    return np.concatenate([noise, np.asarray(scenes.scene_set(obstacle_env, 64).obs)])


@pytest.mark.parametrize("space_name", list(spaces.SPACES))
def test_every_space_exports_and_matches_jax(space_run, observations, tmp_path, space_name):
    run = space_run(space_name)
    files = [deploy.export_onnx(run, tmp_path / "policy.onnx"), deploy.export_numpy(run, tmp_path / "policy.npz")]
    for path in files:
        check = deploy.verify(run, path, observations)
        assert check.ok, check.line()
        assert check.exact == (space_name in export.EXACT_SPACES)
    want = export._jax_actions(run, observations)
    assert want.shape == (len(observations), 6) and len(np.unique(want, axis=0)) > 1  # lookups/branches exercised
    if space_name in export.HYBRID_SPACES:
        chosen = run.trainer.policy(run.params, run.obs_stats, jnp.asarray(observations))
        assert set(np.asarray(chosen["type"]).tolist()) == {0, 1, 2}
        assert 0.05 < np.mean(np.abs(np.asarray(chosen["args"])) >= 1.0) < 0.95  # the clip exercised both ways
    onnx_policy, numpy_policy_ = deploy.OnnxPolicy(files[0]), deploy.NumpyPolicy(files[1])
    assert onnx_policy.meta == numpy_policy_.meta == export.policy_meta(run)
    # the file format stays readable by older runtimes than the installed onnx package writes for
    assert export.onnx_model(run).ir_version == export.IR_VERSION == 8
    np.testing.assert_array_equal(numpy_policy_(observations[0]), numpy_policy_.batch(observations[:1])[0])


@pytest.mark.parametrize("space_name, activation", [
    ("continuous", "tanh"), ("continuous_tanh", "tanh"), ("continuous", "relu"), ("continuous", "silu"),
    ("continuous", "elu"),
])
def test_trunk_activations_and_loud_heads(obstacle_env, observations, tmp_path, space_name, activation):
    run = _run(obstacle_env, space_name, activation)
    for path in (deploy.export_onnx(run, tmp_path / "p.onnx"), deploy.export_numpy(run, tmp_path / "p.npz")):
        assert deploy.verify(run, path, observations).max_abs_gap < 1e-5
    # a head whose outputs reach far past ±1: clipped in both, as the env would
    run = _run(obstacle_env, space_name, activation, head_gain=1000.0)
    for path in (deploy.export_onnx(run, tmp_path / "p.onnx"), deploy.export_numpy(run, tmp_path / "p.npz")):
        assert deploy.verify(run, path, observations).max_abs_gap < 1e-3
    assert np.abs(export._jax_actions(run, observations)).max() == 1.0


def test_export_refuses_what_it_cannot_express(obstacle_env, tmp_path):
    with pytest.raises(ValueError, match="ppo.activation='gelu' cannot be exported; exportable: tanh, relu"):
        deploy.export_onnx(_run(obstacle_env, "continuous", "gelu"), tmp_path / "x.onnx")
    run = _run(obstacle_env)
    fake = run._replace(space=type("Space", (), {"name": "mixture"})())
    with pytest.raises(ValueError, match="action_space='mixture' cannot be exported; exportable: continuous"):
        deploy.export_numpy(fake, tmp_path / "x.npz")
    with pytest.raises(ValueError, match=r"end in .npz \(NumPy\) or .onnx; got '.pt'"):
        deploy.load_policy(tmp_path / "x.pt")


def test_the_numpy_policy_runs_without_jax_or_armjax(space_run, observations, tmp_path):
    """numpy_policy.py copied alone next to an .npz: jax, flax, armjax and onnxruntime unimportable."""
    run = space_run("h_ppo")
    npz = deploy.export_numpy(run, tmp_path / "policy.npz")
    np.save(tmp_path / "obs.npy", observations[:32])
    code = (
        "import importlib.util, json, sys\n"
        "for m in ('jax', 'jaxlib', 'flax', 'armjax', 'onnx', 'onnxruntime', 'mujoco'): sys.modules[m] = None\n"
        f"spec = importlib.util.spec_from_file_location('numpy_policy', {numpy_policy.__file__!r})\n"
        "mod = importlib.util.module_from_spec(spec); spec.loader.exec_module(mod)\n"
        "import numpy as np\n"
        f"p = mod.NumpyPolicy({str(npz)!r})\n"
        f"obs = np.load({str(tmp_path / 'obs.npy')!r})\n"
        "print(json.dumps({'batch': p.batch(obs).tolist(), 'one': p(obs[0]).tolist(), 'env': p.meta['env']}))\n"
    )
    out = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    # equal up to the BLAS's blocking of a batch against one row
    here = deploy.NumpyPolicy(npz).batch(observations[:32])
    np.testing.assert_allclose(np.asarray(out["batch"], np.float32), here, atol=1e-6)
    np.testing.assert_allclose(np.asarray(out["one"], np.float32), here[0], atol=1e-6)
    assert out["env"] == "arm_reach_obstacles"


def test_metadata_carries_the_observation_layout(space_run, obstacle_env, tmp_path):
    meta = deploy.OnnxPolicy(deploy.export_onnx(space_run("cartesian_steps"), tmp_path / "p.onnx")).meta
    features = meta["observation"]["features"]
    assert {k: tuple(v["slice"]) for k, v in features.items()} == {
        k: (s.start, s.stop) for k, s in obstacle_env.observation_layout.items()}
    assert features["target"]["source"] == "task" and "workspace_radius" in features["target"]["description"]
    assert all(features[k]["source"] == "task" for k in ("obstacle_position", "obstacle_radius", "obstacle_active"))
    assert meta["observation_size"] == obstacle_env.observation_size and meta["action_size"] == 6
    assert np.allclose(meta["action_scale"], np.asarray(obstacle_env.step_size))
    assert any("linearised at the observed joint angles" in s for s in meta["after_action"])
    lines = numpy_policy.describe(meta, ["qpos", "target"]).splitlines()
    assert len(lines) == 2 and lines[0].split()[:2] == ["0:6", "qpos"]


def test_the_tracking_policy_exports_with_its_plan_features(track_env, tmp_path):
    run = _run(track_env, "continuous")
    # the bank's first observations, and random ones for plan features away from the start's
    noise = np.random.default_rng(3).normal(size=(64, track_env.observation_size)).astype(np.float32)
    obs = np.concatenate([np.asarray(scenes.scene_set(track_env, 4).obs), noise])
    for path in (deploy.export_onnx(run, tmp_path / "p.onnx"), deploy.export_numpy(run, tmp_path / "p.npz")):
        assert deploy.verify(run, path, obs).ok
        features = deploy.load_policy(path).meta["observation"]["features"]
        layout = track_env.observation_layout
        assert features["plan"]["slice"] == [layout["plan"].start, layout["plan"].stop]
        assert features["plan_left"]["slice"] == [layout["plan_left"].start, track_env.observation_size]
        assert features["plan"]["source"] == features["plan_left"]["source"] == "planner"
        meta = deploy.load_policy(path).meta
        assert meta["observation"]["constants"]["track_lookahead"] == list(track_env.config.track.lookahead)
        assert any(s.startswith("track.feedforward") for s in meta["after_action"])


def test_cli_export_writes_and_checks_each_format(space_run, monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(deploy_cli, "load", lambda run_dir: space_run("multi_discrete"))
    # 64 held-out scenes: the shape the observations fixture compiled already
    assert deploy_cli.main(["export", str(tmp_path), "--check-episodes", "64"]) == 0
    assert (tmp_path / "policy.onnx").exists() and (tmp_path / "policy.npz").exists()
    assert capsys.readouterr().out.count(": ok") == 2
    assert deploy_cli.main(["export", str(tmp_path), "--format", "numpy", "-o", str(tmp_path / "arm.npz"),
                            "--check-episodes", "64"]) == 0
    assert (tmp_path / "arm.npz").exists() and not (tmp_path / "arm.onnx").exists()


def test_exported_policy_plays_the_held_out_scenes_as_jax_does(reach_env):
    run = _run(reach_env, "continuous")
    program = export.policy_program(run)

    class InMemory:  # an exported program without a file
        def batch(self, obs):
            return numpy_policy.run(program, obs)

    episodes = 16
    got = deploy.exported_success(run, InMemory(), episodes)
    want = scenes.evaluate_run(run, episodes)
    assert got["episodes"] == want["episodes"] == episodes
    assert got["success_rate"] == want["success_rate"]
    assert got["final_distance_mean"] == pytest.approx(want["final_distance_mean"], abs=1e-4)
