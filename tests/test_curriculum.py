"""Curriculum, held-out scene sets and warm starts (the sim-to-real options:
tests/test_env_sim_to_real.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import checkpoint, curriculum, scenes
from armjax.config import from_dict
from armjax.curriculum import CurriculumConfig, CurriculumState
from armjax.envs.base import vector_step

def _reset(env, n, seed=0, task=None):
    return env.reset_batch(jax.random.split(jax.random.PRNGKey(seed), n), task)


# ------------------------------------------------------------------ curriculum
def _feed(cfg, rates, state=None):
    state = CurriculumState.zeros() if state is None else state
    stages = []
    for r in rates:
        state = curriculum.update(cfg, state, jnp.asarray(r, jnp.float32), jnp.asarray(10.0))
        stages.append(int(state.stage))
    return state, stages


def test_stage_advances_on_rolling_success_after_min_iterations():
    cfg = CurriculumConfig(stages=({}, {}, {}), threshold=0.8, window=4, min_iterations=3)
    # perfect from the start: advances exactly when min_iterations is reached
    _, stages = _feed(cfg, [1.0] * 7)
    assert stages == [0, 0, 1, 1, 1, 2, 2]
    # below threshold: never advances
    _, stages = _feed(cfg, [0.7] * 20)
    assert stages == [0] * 20
    # a single good iteration after poor ones does not pass a 0.8 average
    state, stages = _feed(cfg, [0.0] * 5 + [1.0])
    assert stages[-1] == 0 and float(state.rolling_success) < 0.8
    # iterations with no finished episode leave the average alone
    s = curriculum.update(cfg, state, jnp.asarray(1.0), jnp.asarray(0.0))
    assert float(s.average) == float(state.average) and int(s.iterations) == int(state.iterations) + 1


def test_rolling_success_is_bias_corrected():
    cfg = CurriculumConfig(stages=({}, {}), threshold=0.99, window=10, min_iterations=0)
    state, _ = _feed(cfg, [0.5, 0.5, 0.5])
    assert float(state.rolling_success) == pytest.approx(0.5, abs=1e-6)


def test_stage_table_fills_defaults_and_rejects_unknown(obstacle_env):
    cfg = CurriculumConfig(stages=({"max_obstacles": 0, "min_obstacles": 0}, {"obstacle_scale": 0.5}))
    table = curriculum.stage_table(cfg, obstacle_env.default_task())
    np.testing.assert_array_equal(table["max_obstacles"], [0, 3])
    np.testing.assert_allclose(table["obstacle_scale"], [1.0, 0.5])
    with pytest.raises(ValueError, match="unknown task parameter"):
        curriculum.stage_table(CurriculumConfig(stages=({"obstacles": 2},)), obstacle_env.default_task())
    with pytest.raises(ValueError, match="unknown curriculum option"):
        from_dict({"curriculum": {"stages": [], "treshold": 0.5}})


def test_task_parameters_set_the_scene_and_survive_auto_reset(obstacle_env):
    env = obstacle_env
    n = 32
    task = dict(env.default_task())
    task.update(min_obstacles=jnp.asarray(0), max_obstacles=jnp.asarray(0))
    batch = jax.tree.map(lambda v: jnp.broadcast_to(v, (n,)), task)
    s = _reset(env, n, task=batch)
    assert int(s.info["obstacles"]["active"].sum()) == 0
    # a stage with one small obstacle: every env gets exactly one, scaled
    batch = {**batch, "min_obstacles": jnp.ones(n, jnp.int32), "max_obstacles": jnp.ones(n, jnp.int32),
             "obstacle_scale": jnp.full(n, 0.5)}
    s = _reset(env, n, task=batch)
    active = np.asarray(s.info["obstacles"]["active"])
    assert (active.sum(1) <= 1).all() and active.sum() >= n - 2
    assert float(s.info["obstacles"]["radius"][active].max()) <= env.config.obstacles.radius[1] * 0.5 + 1e-6
    # episodes ended by the time limit start again at the same stage
    s = s.replace(info={**s.info, "step": jnp.full(n, env.config.episode_length - 1, jnp.int32)})
    out = jax.jit(lambda s, a: vector_step(env, s, a, max_resets=n))(s, jnp.zeros((n, 6)))
    assert float(out.done.sum()) == n
    assert (np.asarray(out.info["obstacles"]["active"]).sum(1) <= 1).all()
    np.testing.assert_array_equal(out.info["task"]["max_obstacles"], 1)


def test_curriculum_state_is_checkpointed(tmp_path):
    from armjax.config import build, compose

    cfg = compose(["env=arm_reach_obstacles", "curriculum=obstacles", "ppo.num_envs=16", "ppo.rollout_length=4",
                   "ppo.num_minibatches=1", "ppo.num_epochs=1", "ppo.hidden=[8]"])
    assert cfg.curriculum.stages
    env, space, trainer = build(cfg)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    # stage 1 of curriculum/obstacles.yaml: one or two obstacles
    state = state.replace(curriculum=state.curriculum.replace(stage=jnp.asarray(1, jnp.int32)))
    state, m = jax.jit(trainer.iterate, static_argnums=1)(state, 1)
    assert float(m["curriculum/stage"][0]) == 1.0
    np.testing.assert_array_equal(state.env_state.info["task"]["max_obstacles"], 2)
    mngr = checkpoint.manager(tmp_path / "ck")
    checkpoint.save(mngr, 1, state)
    template = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    restored = checkpoint.restore(mngr, template)
    assert int(restored.curriculum.stage) == 1


# ------------------------------------------------------------------ scenes
def test_same_seed_same_scenes_and_heldout_seed_differs(obstacle_env):
    a = scenes.scene_set(obstacle_env, 16, seed=11)
    b = scenes.scene_set(obstacle_env, 16, seed=11)
    for x, y in zip(jax.tree.leaves((a.physics, a.info["target"], a.info["obstacles"])),
                    jax.tree.leaves((b.physics, b.info["target"], b.info["obstacles"]))):
        np.testing.assert_array_equal(x, y)
    c = scenes.scene_set(obstacle_env, 16)
    assert not np.array_equal(a.info["target"], c.info["target"])


def test_play_reports_clearance(obstacle_env):
    env = obstacle_env
    s = scenes.scene_set(env, 8, seed=3)
    out = jax.jit(lambda s, k: scenes.play(env, lambda st, k: jnp.zeros((8, 6)), s, k))(s, jax.random.PRNGKey(0))
    start = jax.vmap(env.clearance)(s.physics.qpos, s.info["obstacles"])
    # holding still: no collision, clearance never above the start's
    assert float(out["collision"].sum()) == 0.0
    assert (np.asarray(out["min_clearance"]) <= np.asarray(start) + 1e-6).all()
    summary = scenes.summarize(out, s)
    assert summary["episodes"] == 8 and "min_clearance_percentiles_m" in summary
    # holding still never reaches a target: eight time-outs, no collision
    f = summary["failures"]
    assert f["collisions"] == 0 and f["timeouts"] == 8 and f["collision_step_quartiles"] is None
    counts = np.asarray(s.info["obstacles"]["active"]).sum(-1)
    assert set(f["success_by_obstacle_count"]) == {str(int(k)) for k in np.unique(counts)}


def test_scenes_cli_stdout_is_the_json_alone(monkeypatch, capsys):
    """Libraries that print while loading (MJX reports its optional backends
    on stdout) must not break `python -m armjax scenes ... > result.json`."""
    import json

    monkeypatch.setattr("armjax.cli.scenes.load", lambda d: print("import chatter") or object())
    monkeypatch.setattr(scenes, "evaluate_run", lambda *a, **k: print("progress") or {"success_rate": 1.0})
    from armjax.cli import scenes as scenes_cli

    assert scenes_cli.main(["runs/x"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out) == {"success_rate": 1.0}
    assert "import chatter" in err and "progress" in err


def test_obstacle_preset_scales_with_the_backend():
    from armjax.config import compose

    cpu = compose(["env=arm_reach_obstacles", "physics=mujoco"])
    mjx = compose(["env=arm_reach_obstacles", "physics=mjx"])
    assert (cpu.ppo.num_envs, cpu.ppo.total_env_steps) == (1024, 30e6)
    assert (mjx.ppo.num_envs, mjx.ppo.total_env_steps) == (2048, 60e6)
    auto = compose(["env=arm_reach_obstacles"])  # this CPU: chain, with the CPU figures
    assert auto.ppo.num_envs == 1024
    assert compose(["env=arm_reach_obstacles", "physics=mjx", "ppo.num_envs=64"]).ppo.num_envs == 64


# -------------------------------------------------------------- warm start
def test_warm_start_embeds_a_reach_policy_into_the_obstacle_task(tmp_path):
    from armjax.artifacts import warm_start
    from armjax.config import build, compose

    small = ["ppo.num_envs=8", "ppo.rollout_length=4", "ppo.num_minibatches=1", "ppo.num_epochs=1", "ppo.hidden=[16]"]
    _, _, reach_tr = build(compose(["env=arm_reach", *small]))
    reach = jax.jit(reach_tr.init)(jax.random.PRNGKey(0))
    # a normalizer with real statistics, so the embedding is checked with them
    obs = jax.random.normal(jax.random.PRNGKey(1), (64, 28)) * 2.0 + 0.5
    reach = reach.replace(obs_stats=reach.obs_stats.update(obs))
    (tmp_path / "reach").mkdir()
    checkpoint.save(checkpoint.manager(tmp_path / "reach" / "checkpoints"), 1, reach)

    env, _, obst_tr = build(compose(["env=arm_reach_obstacles", *small]))
    fresh = jax.jit(obst_tr.init)(jax.random.PRNGKey(5))
    warm = warm_start(fresh, tmp_path / "reach")
    s = _reset(env, 6)
    a_obst = obst_tr.policy(warm.params, warm.obs_stats, s.obs)
    a_reach = reach_tr.policy(reach.params, reach.obs_stats, s.obs[:, :28])
    np.testing.assert_allclose(a_obst, a_reach, atol=1e-5)

    # a network of another width is an error naming the parameter
    _, _, wide = build(compose(["env=arm_reach_obstacles", *small[:-1], "ppo.hidden=[32]"]))
    with pytest.raises(ValueError, match="shape"):
        warm_start(jax.jit(wide.init)(jax.random.PRNGKey(0)), tmp_path / "reach")
