"""The sim-to-real part (armjax/envs/reach/sim_to_real.py, helpers in
armjax/envs/robust.py): randomized dynamics, action delay and noise,
observation noise and the stacked frame history, all under `env.robust`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import envs, scenes
from armjax.envs.base import vector_step
from armjax.envs.reach import RobustConfig
from armjax.envs.reach.sim_to_real import SimToReal

DR = dict(mass_scale=(0.8, 1.2), damping_scale=(0.5, 2.0), armature_scale=(0.5, 2.0), gain_scale=(0.8, 1.2))


def _reset(env, n, seed=0, task=None):
    return env.reset_batch(jax.random.split(jax.random.PRNGKey(seed), n), task)


def test_off_by_default_the_part_draws_nothing(reach_env):
    part = reach_env.sim_to_real
    info, frame = {}, jnp.arange(4.0)
    assert part.reset(jax.random.PRNGKey(0), info) is None and info == {}  # no draws, no noise key
    action = jnp.full(6, 0.5)
    applied, key = part.applied(action, info)
    assert applied is action and key is None and info == {}
    assert part.first(frame, info) is frame and part.stack(frame, info) is frame


def test_the_delay_queue_and_the_history_of_one_part(reach_env):
    part = SimToReal(RobustConfig(action_delay=(1, 1), history=2), reach_env.model)
    info = {}
    assert part.reset(jax.random.PRNGKey(0), info) is None and int(info["delay"]) == 1
    first, second = jnp.full(6, 0.25), jnp.full(6, -0.5)
    applied, _ = part.applied(first, info)
    np.testing.assert_array_equal(applied, np.zeros(6))  # one step late: the queue's zeros (hold)
    np.testing.assert_array_equal(part.applied(second, info)[0], first)
    obs = part.first(jnp.arange(3.0), info)
    np.testing.assert_array_equal(obs, [0, 1, 2, 0, 1, 2])  # the first frame twice
    np.testing.assert_array_equal(part.stack(jnp.full(3, 7.0), info), [7, 7, 7, 0, 1, 2])


def test_randomized_fields_differ_per_env_and_stay_in_range():
    env = envs.make("arm_reach", physics="mujoco", robust=DR)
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
    heavy = envs.make("arm_reach", physics="mujoco", robust={"mass_scale": (2.0, 2.0), "gain_scale": (0.5, 0.5)})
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
        env = envs.make("arm_reach", physics=backend, robust=DR)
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
    with pytest.raises(ValueError, match=r"env.robust.mass_scale=\[1.2, 0.8\]: need \[lo, hi\]"):
        envs.make("arm_reach", physics="mujoco", robust={"mass_scale": (1.2, 0.8)})
    with pytest.raises(ValueError, match=r"env.robust.action_delay=\[2, 1\]"):
        envs.make("arm_reach", physics="mujoco", robust={"action_delay": (2, 1)})
    with pytest.raises(ValueError, match="unknown env.robust.obs_noise"):
        envs.make("arm_reach", physics="mujoco", robust={"obs_noise": {"qacc": 0.1}})
    with pytest.raises(ValueError, match="env.robust.history=0: must be >= 1"):
        RobustConfig(history=0)


@pytest.mark.parametrize("k", [1, 3])
def test_action_delay_is_exactly_k_steps(k):
    plain = envs.make("arm_reach", physics="mujoco")
    late = envs.make("arm_reach", physics="mujoco", robust={"action_delay": (k, k)})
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
    env = envs.make("arm_reach", physics="mujoco", robust={"action_delay": (0, 2)})
    d = np.asarray(_reset(env, 300).info["delay"])
    assert set(d.tolist()) == {0, 1, 2}


def test_observation_noise_statistics():
    sigma = {"qpos": 0.02, "qvel": 0.0, "target": 0.03, "obstacles": 0.0}
    clean = envs.make("arm_reach", physics="mujoco")
    noisy = envs.make("arm_reach", physics="mujoco", robust={"obs_noise": sigma})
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
    env = envs.make("arm_reach", physics="mujoco", robust={"action_noise": 0.1})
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
    env = envs.make("arm_reach", physics="mujoco", robust={"history": 3})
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
    c = env.config.robust
    assert c.mass_scale is not None and c.action_delay[1] > 0 and c.action_noise > 0
    s = _reset(env, 8)
    out = jax.jit(lambda s, a: vector_step(env, s, a, 1))(s, jnp.zeros((8, 6)))
    assert out.obs.shape == (8, env.observation_size) and np.isfinite(np.asarray(out.obs)).all()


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
    perturbed, nominal = perturbed.config.robust, nominal.sim_to_real
    assert perturbed.action_delay == (2, 2) and nominal.delay == (0, 0)
    assert perturbed.mass_scale == (0.7, 1.3) and nominal.config.mass_scale is None
    assert not nominal.dynamics.enabled and nominal.obs_noise["qpos"] == 0.0 and nominal.history == 2
