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


@pytest.mark.parametrize("fade", [0.0, 0.1])
def test_proximity_term_and_its_fade_near_the_target(fade):
    env = envs.make(
        "arm_reach_obstacles", physics="mujoco", proximity_margin=0.05, proximity_fade=fade,
        reward_scales={"proximity": -0.5},
    )
    s = jax.jit(env.reset)(jax.random.PRNGKey(3))
    # one sphere 2 cm from the forearm's capsule surface (half the margin in),
    # and the target 5 cm from the end-effector (half the fade distance)
    caps = env.chain.capsules(s.physics.qpos)
    link = 3
    mid = (caps.a[link] + caps.b[link]) / 2
    axis = caps.b[link] - caps.a[link]
    side = jnp.cross(axis, jnp.array([0.0, 0.0, 1.0]))
    side = side / jnp.linalg.norm(side)
    obstacles = dict(s.info["obstacles"])
    obstacles["active"] = jnp.array([True] + [False] * (obstacles["active"].shape[0] - 1))
    obstacles["radius"] = obstacles["radius"].at[0].set(0.03)
    obstacles["half_axis"] = obstacles["half_axis"].at[0].set(0.0)
    obstacles["center"] = obstacles["center"].at[0].set(mid + side * (caps.radius[link] + 0.03 + 0.02))
    ee = env.chain.ee_pos(s.physics.qpos)
    s = s.replace(info={**s.info, "obstacles": obstacles, "target": ee + jnp.array([0.0, 0.05, 0.0])})
    out = jax.jit(env.step_episode)(s, jnp.zeros(6))
    clearance = float(env.clearance(out.physics.qpos, obstacles))
    assert 0.0 < clearance < 0.05
    inside = (0.05 - clearance) / 0.05
    dist = float(out.metrics["distance"])
    expected = -0.5 * inside * (min(dist / fade, 1.0) if fade else 1.0)
    assert float(out.metrics["reward/proximity"]) == pytest.approx(expected, abs=1e-5)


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


def _one_obstacle(center, radius, half_axis=(0.0, 0.0, 0.0)):
    far = [0.0, 0.0, -10.0]
    return {
        "center": jnp.array([center, far, far], jnp.float32),
        "half_axis": jnp.array([half_axis, [0, 0, 0], [0, 0, 0]], jnp.float32),
        "radius": jnp.array([radius, 0.05, 0.05], jnp.float32),
        "active": jnp.array([True, False, False]),
        "capsule": jnp.array([any(half_axis), False, False]),
    }


def test_collision_on_constructed_poses(obstacle_env):
    env = obstacle_env
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    q = np.asarray(s.physics.qpos)
    model, data = env.model, mujoco.MjData(env.model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    forearm = model.geom("forearm_link_capsule").id
    center = data.geom_xpos[forearm]
    axis = data.geom_xmat[forearm].reshape(3, 3)[:, 2]
    r_link = model.geom_size[forearm, 0]
    normal = np.cross(axis, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    step = jax.jit(env.step_episode)

    # an obstacle sphere 1 cm into the forearm capsule: collision
    hit = _one_obstacle(center + normal * (r_link + 0.04 - 0.01), 0.04)
    out = step(s.replace(info={**s.info, "obstacles": hit}), jnp.zeros(6))
    assert float(out.metrics["collision"]) == 1.0 and float(out.done) == 1.0
    assert float(out.metrics["reward/collision"]) == env.reward_scales["collision"]

    # 10 cm beside the forearm, clear of every link: no collision, and the
    # clearance equals a direct computation against all link capsules
    clear_center = center + normal * (r_link + 0.04 + 0.10)
    clear = _one_obstacle(clear_center, 0.04)
    out = step(s.replace(info={**s.info, "obstacles": clear}), jnp.zeros(6))
    assert float(out.metrics["collision"]) == 0.0
    data.qpos[:] = np.asarray(out.physics.qpos)
    mujoco.mj_kinematics(model, data)
    gaps = []
    for g in range(model.ngeom):
        if model.geom_group[g] != 3:
            continue
        c, ax = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g, 1]
        t = np.linspace(-1, 1, 2001)[:, None]
        pts = c + t * ax
        gaps.append(np.linalg.norm(pts - clear_center, axis=1).min() - model.geom_size[g, 0] - 0.04)
    assert float(env.clearance(out.physics.qpos, clear)) == pytest.approx(min(gaps), abs=1e-4)
    assert min(gaps) > 0.05


def test_table_collision(reach_env):
    env = reach_env
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    down = jnp.array([0.0, 1.9, 0.5, 0.0, -1.57, 0.0])  # upper arm folded into the table
    s = s.replace(physics=s.physics.replace(qpos=down, ctrl=down))
    out = jax.jit(env.step_episode)(s, jnp.zeros(6))
    assert float(out.metrics["collision"]) == 1.0


def test_obstacles_clear_start_and_goal_and_lie_near_the_path(obstacle_env):
    env = obstacle_env
    s = _batch_reset(env, 256, seed=2)
    obstacles = s.info["obstacles"]
    active = np.asarray(obstacles["active"])
    counts = active.sum(1)
    assert counts.min() >= 1 and counts.max() <= 3 and len(set(counts.tolist())) == 3
    start = jax.vmap(env.clearance)(s.physics.qpos, obstacles)
    goal = jax.vmap(env.clearance)(s.info["goal_qpos"], obstacles)
    assert float(start.min()) > env.config.obstacle_margin
    assert float(goal.min()) > env.config.obstacle_margin
    np.testing.assert_allclose(jax.vmap(env.chain.ee_pos)(s.info["goal_qpos"]), s.info["target"], atol=1e-5)
    # each active obstacle is within a few offsets of the start→target line
    ee0 = jax.vmap(env.chain.ee_pos)(s.physics.qpos)
    from armjax.geometry import point_segment_distance

    d = point_segment_distance(obstacles["center"], ee0[:, None], s.info["target"][:, None])
    assert float(np.median(np.asarray(d)[active])) < 3 * env.config.obstacle_path_offset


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
