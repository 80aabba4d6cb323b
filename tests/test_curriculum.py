"""Curriculum, domain randomization, action delay and noise, observation noise
and history, held-out scene sets."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import checkpoint, curriculum, envs, scenes
from armjax.curriculum import CurriculumConfig, CurriculumState
from armjax.envs.base import vector_step

DR = dict(mass_scale=(0.8, 1.2), damping_scale=(0.5, 2.0), armature_scale=(0.5, 2.0), gain_scale=(0.8, 1.2))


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
        curriculum.make_config({"stages": [], "treshold": 0.5})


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
    assert float(s.info["obstacles"]["radius"][active].max()) <= env.config.obstacle_radius[1] * 0.5 + 1e-6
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
    assert cfg["curriculum"]["stages"]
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


# ----------------------------------------------------- domain randomization
def test_randomized_fields_differ_per_env_and_stay_in_range():
    env = envs.make("arm_reach", physics="mujoco", **DR)
    s = _reset(env, 64)
    dyn = s.info["dynamics"]
    m = env.model
    links = m.body_dofnum > 0
    ratio = np.asarray(dyn["body_mass"])[:, links] / m.body_mass[links]
    assert ratio.min() >= 0.8 - 1e-6 and ratio.max() <= 1.2 + 1e-6
    assert ratio.std(0).min() > 0.05  # each link's mass varies across envs
    np.testing.assert_allclose(np.asarray(dyn["body_mass"])[:, ~links], np.broadcast_to(m.body_mass[~links], (64, (~links).sum())))
    np.testing.assert_allclose(
        np.asarray(dyn["body_inertia"])[:, links] / m.body_inertia[links], np.repeat(ratio[..., None], 3, -1), rtol=1e-5
    )
    for field, model_value, lo, hi in (
        ("dof_damping", m.dof_damping, 0.5, 2.0),
        ("dof_armature", m.dof_armature, 0.5, 2.0),
    ):
        r = np.asarray(dyn[field]) / model_value
        assert r.min() >= lo - 1e-6 and r.max() <= hi + 1e-6 and r.std(0).min() > 0.1, field
    kp = np.asarray(dyn["actuator_gainprm"])[:, :, 0] / m.actuator_gainprm[:, 0]
    assert kp.min() >= 0.8 - 1e-6 and kp.max() <= 1.2 + 1e-6 and kp.std(0).min() > 0.05
    np.testing.assert_allclose(
        np.asarray(dyn["actuator_biasprm"])[:, :, 1] / m.actuator_biasprm[:, 1], kp, rtol=1e-5
    )
    # fresh per episode, and off by default
    s2 = _reset(env, 64, seed=1)
    assert not np.allclose(s2.info["dynamics"]["body_mass"], dyn["body_mass"])
    assert "dynamics" not in _reset(envs.make("arm_reach", physics="mujoco"), 2).info


def test_randomized_dynamics_change_the_motion_and_the_batch_stays_pure():
    nominal = envs.make("arm_reach", physics="mujoco")
    heavy = envs.make("arm_reach", physics="mujoco", mass_scale=(2.0, 2.0), gain_scale=(0.5, 0.5))
    s = _reset(nominal, 4)
    a = jnp.full((4, 6), 1.0)
    step = jax.jit(jax.vmap(nominal.step_episode))
    ref = step(s, a).physics.qpos
    s_heavy = s.replace(info={**s.info, "dynamics": _reset(heavy, 4).info["dynamics"]})
    slow = jax.jit(jax.vmap(heavy.step_episode))(s_heavy, a).physics.qpos
    assert float(jnp.abs(slow - ref).max()) > 1e-3
    # the same MuJoCo batch, stepped again without fields: nominal values are back
    np.testing.assert_array_equal(step(s, a).physics.qpos, ref)


@pytest.mark.mjx
def test_backends_agree_on_a_randomized_trajectory():
    """As test_physics.py::test_backends_agree_on_a_trajectory, with every
    randomization on: both backends see the same per-env model fields."""
    n, steps = 4, 50
    actions = jax.random.uniform(jax.random.PRNGKey(1), (steps, n, 6), minval=-1, maxval=1)
    result = {}
    for backend in ("mujoco", "mjx"):
        env = envs.make("arm_reach", physics=backend, **DR)
        s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n))

        def roll(s, env=env):
            def body(s, a):
                s = jax.vmap(env.step_episode)(s, a)
                return s, s.physics.qpos

            return jax.lax.scan(body, s, actions)[1]

        result[backend] = jax.jit(roll)(s)
        result[backend + "_dyn"] = s.info["dynamics"]["body_mass"]
    np.testing.assert_array_equal(result["mujoco_dyn"], result["mjx_dyn"])
    assert np.asarray(result["mujoco_dyn"]).std(0).max() > 0  # envs do differ
    np.testing.assert_allclose(result["mujoco"], result["mjx"], atol=1e-4)


def test_bad_randomization_options_are_errors():
    with pytest.raises(ValueError, match="mass_scale"):
        envs.make("arm_reach", physics="mujoco", mass_scale=(1.2, 0.8))
    with pytest.raises(ValueError, match="action_delay"):
        envs.make("arm_reach", physics="mujoco", action_delay=(2, 1))
    with pytest.raises(ValueError, match="unknown obs_noise"):
        envs.make("arm_reach", physics="mujoco", obs_noise={"qacc": 0.1})


# ---------------------------------------------------------- delay and noise
@pytest.mark.parametrize("k", [1, 3])
def test_action_delay_is_exactly_k_steps(k):
    plain = envs.make("arm_reach", physics="mujoco")
    late = envs.make("arm_reach", physics="mujoco", action_delay=(k, k))
    n, steps = 3, 8
    actions = jax.random.uniform(jax.random.PRNGKey(2), (steps, n, 6), minval=-1, maxval=1)

    def ctrl_trace(env, acts):
        s = _reset(env, n)

        def body(s, a):
            s = jax.vmap(env.step_episode)(s, a)
            return s, s.physics.ctrl - 0.0

        return jax.jit(lambda s: jax.lax.scan(body, s, acts)[1])(s)

    s0 = _reset(plain, n)
    delayed = ctrl_trace(late, actions)
    # the delayed arm holds its start targets for k steps, then follows the
    # undelayed one's targets k steps behind
    np.testing.assert_array_equal(delayed[:k], np.broadcast_to(s0.physics.ctrl, (k, n, 6)))
    ahead = ctrl_trace(plain, actions[: steps - k])
    np.testing.assert_allclose(delayed[k:], ahead, atol=1e-6)


def test_delay_is_drawn_per_episode_within_range():
    env = envs.make("arm_reach", physics="mujoco", action_delay=(0, 2))
    d = np.asarray(_reset(env, 300).info["delay"])
    assert set(d.tolist()) == {0, 1, 2}


def test_observation_noise_statistics():
    sigma = {"qpos": 0.02, "qvel": 0.0, "target": 0.03, "obstacles": 0.0}
    clean = envs.make("arm_reach", physics="mujoco")
    noisy = envs.make("arm_reach", physics="mujoco", obs_noise=sigma)
    n = 4000
    a, b = _reset(clean, n), _reset(noisy, n)
    # the task is the same with or without noise: only what is seen differs
    np.testing.assert_array_equal(a.physics.qpos, b.physics.qpos)
    np.testing.assert_array_equal(a.info["target"], b.info["target"])
    half = np.asarray((noisy.joint_high - noisy.joint_low) / 2)
    dq = np.asarray(b.obs[:, :6] - a.obs[:, :6]) * half
    assert np.abs(dq.mean(0)).max() < 0.003
    np.testing.assert_allclose(dq.std(0), 0.02, rtol=0.06)
    r = noisy.workspace_radius
    dt = np.asarray(b.obs[:, 15:18] - a.obs[:, 15:18]) * r
    np.testing.assert_allclose(dt.std(0), 0.03, rtol=0.06)
    np.testing.assert_array_equal(b.obs[:, 6:12], a.obs[:, 6:12])  # qvel noise off
    # fresh noise every step, and the reward still uses the true state
    s1 = jax.jit(jax.vmap(noisy.step_episode))(b, jnp.zeros((n, 6)))
    s2 = jax.jit(jax.vmap(clean.step_episode))(a, jnp.zeros((n, 6)))
    np.testing.assert_allclose(s1.reward, s2.reward, atol=1e-5)
    assert not np.allclose(s1.obs[:, :6] - s2.obs[:, :6], b.obs[:, :6] - a.obs[:, :6])


def test_action_noise_statistics():
    env = envs.make("arm_reach", physics="mujoco", action_noise=0.1)
    clean = envs.make("arm_reach", physics="mujoco")
    n = 2000
    s = _reset(env, n)
    a = jnp.zeros((n, 6))
    noisy_ctrl = jax.jit(jax.vmap(env.step_episode))(s, a).physics.ctrl
    ctrl = jax.jit(jax.vmap(clean.step_episode))(s, a).physics.ctrl
    applied = np.asarray(noisy_ctrl - ctrl) / np.asarray(env.step_size)
    np.testing.assert_allclose(applied.std(0), 0.1, rtol=0.08)
    assert np.abs(applied.mean(0)).max() < 0.01


def test_observation_history_stacks_frames_newest_first():
    env = envs.make("arm_reach", physics="mujoco", history=3)
    single = envs.make("arm_reach", physics="mujoco")
    f = single.observation_size
    assert env.observation_size == 3 * f
    s = _reset(env, 2)
    np.testing.assert_array_equal(s.obs[:, :f], s.obs[:, f : 2 * f])
    step = jax.jit(jax.vmap(env.step_episode))
    frames = [s.obs[:, :f]]
    for i in range(3):
        s = step(s, jnp.full((2, 6), 0.5))
        frames.append(s.obs[:, :f])
    np.testing.assert_array_equal(s.obs[:, f : 2 * f], frames[-2])
    np.testing.assert_array_equal(s.obs[:, 2 * f :], frames[-3])


def test_robust_preset_builds_and_steps():
    env = envs.make("arm_reach_obstacles_robust", physics="mujoco")
    c = env.config
    assert c.mass_scale is not None and c.action_delay[1] > 0 and c.action_noise > 0
    s = _reset(env, 8)
    out = jax.jit(lambda s, a: vector_step(env, s, a, 1))(s, jnp.zeros((8, 6)))
    assert out.obs.shape == (8, env.observation_size) and np.isfinite(np.asarray(out.obs)).all()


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


def test_env_like_applies_the_evaluation_conditions():
    """The robustness table's perturbed env keeps the run's observation layout
    and turns on exactly the perturbations it names."""
    import types

    from armjax.config import compose

    cfg = compose(["env=arm_reach_obstacles_robust", "physics=mujoco"])
    run = types.SimpleNamespace(config=cfg)
    perturbed = scenes.env_like(run, **scenes.PERTURBED)
    nominal = scenes.env_like(run, **scenes.NOMINAL)
    assert perturbed.observation_size == nominal.observation_size  # history kept
    assert perturbed.config.action_delay == (2, 2) and nominal.config.action_delay == (0, 0)
    assert perturbed.config.mass_scale == (0.7, 1.3) and nominal.config.mass_scale is None
    assert not nominal.dynamics.enabled and nominal.config.obs_noise["qpos"] == 0.0


def test_obstacle_preset_scales_with_the_backend():
    from armjax.config import compose

    cpu = compose(["env=arm_reach_obstacles", "physics=mujoco"])
    mjx = compose(["env=arm_reach_obstacles", "physics=mjx"])
    assert (cpu["ppo"]["num_envs"], float(cpu["total_env_steps"])) == (1024, 30e6)
    assert (mjx["ppo"]["num_envs"], float(mjx["total_env_steps"])) == (2048, 60e6)
    auto = compose(["env=arm_reach_obstacles"])  # this CPU: chain, with the CPU figures
    assert auto["ppo"]["num_envs"] == 1024
    assert compose(["env=arm_reach_obstacles", "physics=mjx", "ppo.num_envs=64"])["ppo"]["num_envs"] == 64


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
