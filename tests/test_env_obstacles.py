"""The obstacles part (armjax/envs/reach/obstacles.py): where obstacles are
drawn, the arm's clearance to them, what the policy sees of them, collisions
and the proximity term; without obstacles, a null part that traces nothing."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from armjax import envs
from armjax.envs.reach import ObstacleConfig, obstacles


def _batch_reset(env, n, seed=0):
    return env.reset_batch(jax.random.split(jax.random.PRNGKey(seed), n))


def test_a_task_without_obstacles_gets_the_null_part(reach_env, obstacle_env):
    part = reach_env.obstacles
    assert isinstance(part, obstacles.NoObstacles) and not reach_env.has_obstacles
    assert part.sizes(7) == {} and part.features() == [] and part.terms({}) == {} and part.clearances(None, None) == {}
    assert part.sample() is None and part.carry(None) == {} and not bool(part.hit({}))
    assert float(part.world(jnp.asarray(0.5), None, None)) == 0.5
    assert int(reach_env.default_task()["max_obstacles"]) == 0
    real = obstacle_env.obstacles
    assert isinstance(real, obstacles.Obstacles) and real.terms_on == ("proximity",)
    layout = obstacle_env.observation_layout
    assert list(layout)[7:] == ["obstacle_position", "obstacle_half_axis", "obstacle_radius", "obstacle_active",
                                "nearest_obstacle", "clearance", "link_clearance"]


def test_clearances_of_one_sphere_and_empty_slots(reach_env):
    caps = reach_env.chain.capsules(reach_env.scene.home)
    far = jnp.array([0.0, 0.0, -10.0])
    scene = {"center": jnp.stack([caps.b[-1] + jnp.array([0.0, 0.0, 0.2]), far, far]),
             "half_axis": jnp.zeros((3, 3)), "radius": jnp.array([0.05, 0.05, 0.05]),
             "active": jnp.array([True, False, False])}
    per_slot = np.asarray(obstacles.slot_clearance(caps, scene))
    per_link = np.asarray(obstacles.link_slot_clearance(caps, scene))
    assert per_link.shape == (len(caps.radius), 3) and np.isinf(per_slot[1:]).all()
    assert per_slot[0] == per_link[:, 0].min() and 0.0 < per_slot[0] < 0.2


def test_obstacle_settings_are_checked_where_they_are_set():
    with pytest.raises(ValueError, match="env.obstacles.min_count=2: must be <= max_count=1"):
        ObstacleConfig(min_count=2, max_count=1)
    with pytest.raises(ValueError, match=r"env.obstacles.max_count=4: must be \[0, 3\]"):
        ObstacleConfig(max_count=4)
    with pytest.raises(ValueError, match="unknown .*obstacles option.*max_obstacles.*valid: min_count, max_count"):
        envs.make_config("arm_reach_obstacles", obstacles={"max_obstacles": 2})


@pytest.mark.parametrize("fade", [0.0, 0.1])
def test_proximity_term_and_its_fade_near_the_target(fade):
    env = envs.make("arm_reach_obstacles", physics="mujoco", obstacles={"proximity_margin": 0.05},
                    proximity_fade=fade, reward_scales={"proximity": -0.5})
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


def test_obstacles_clear_start_and_goal_and_lie_near_the_path(obstacle_env):
    env = obstacle_env
    s = _batch_reset(env, 256, seed=2)
    obstacles = s.info["obstacles"]
    active = np.asarray(obstacles["active"])
    counts = active.sum(1)
    assert counts.min() >= 1 and counts.max() <= 3 and len(set(counts.tolist())) == 3
    start = jax.vmap(env.clearance)(s.physics.qpos, obstacles)
    goal = jax.vmap(env.clearance)(s.info["goal_qpos"], obstacles)
    assert float(start.min()) > env.config.pose_margin
    assert float(goal.min()) > env.config.pose_margin
    np.testing.assert_allclose(jax.vmap(env.chain.ee_pos)(s.info["goal_qpos"]), s.info["target"], atol=1e-5)
    # each active obstacle is within a few offsets of the start→target line
    ee0 = jax.vmap(env.chain.ee_pos)(s.physics.qpos)
    from armjax.geometry import point_segment_distance

    d = point_segment_distance(obstacles["center"], ee0[:, None], s.info["target"][:, None])
    assert float(np.median(np.asarray(d)[active])) < 3 * env.config.obstacles.path_offset
