"""Reach anywhere: self-collision counted, success by settling, workspace
starts and targets, and the evaluation's reach figures."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import envs
from armjax.evaluate import rollout_episodes, summarize


@pytest.fixture(scope="module")
def workspace_env():
    return envs.make("arm_reach_workspace", physics="mujoco")


def _state_at(env, qpos, target):
    s = env.reset(jax.random.PRNGKey(0))
    phys = s.physics.replace(qpos=jnp.asarray(qpos, jnp.float32), ctrl=jnp.asarray(qpos[:6], jnp.float32),
                             qvel=jnp.zeros(6))
    ee = env.chain.ee_pos(phys.qpos)
    return s.replace(physics=phys, info={**s.info, "target": jnp.asarray(target, jnp.float32), "prev_ee": ee})


def test_a_self_colliding_pose_ends_the_episode_as_a_collision(reach_env):
    # the forearm folded back onto the upper arm
    q = np.asarray(reach_env.scene.home).copy()
    q[2] = 3.0
    caps = reach_env.chain.capsules(jnp.asarray(q))
    assert float(reach_env.scene.self_clearance(caps)) < 0
    s = _state_at(reach_env, q, [0.3, 0.0, 0.5])
    out = jax.jit(reach_env.step_episode)(s, jnp.zeros(6))
    assert float(out.metrics["collision_self"]) == 1.0 and float(out.metrics["collision"]) == 1.0
    assert float(out.done) == 1.0 and float(out.metrics["success"]) == 0.0
    assert float(reach_env.self_clearance(jnp.asarray(q))) < 0


def test_self_collision_can_be_switched_off():
    env = envs.make("arm_reach", physics="mujoco", self_collision=False, self_guard=None)
    assert env.scene.self_pairs == ()
    assert not np.isfinite(float(env.scene.self_clearance(env.chain.capsules(env.scene.home))))


def test_self_proximity_costs_only_within_its_margin(workspace_env):
    env = workspace_env
    assert env.reward_scales["self_proximity"] < 0 and "self_proximity" in env._terms
    home = np.asarray(env.scene.home)
    near = home.copy()
    # fold the forearm towards the upper arm until its links are 0-1 cm apart
    for angle in np.linspace(0.0, 3.0, 301):
        near[2] = angle
        gap = float(env.self_clearance(jnp.asarray(near)))
        if 0.0 < gap < env.config.self_proximity_margin / 2:
            break
    else:
        pytest.fail("no pose found with links within half the margin")
    step = jax.jit(env.step_episode)
    target = env.chain.ee_pos(jnp.asarray(home)) + 0.3
    far = step(_state_at(env, home, target), jnp.zeros(6)).metrics["reward/self_proximity"]
    close = step(_state_at(env, near, target), jnp.zeros(6)).metrics["reward/self_proximity"]
    assert float(far) == 0.0
    assert float(close) < 0.5 * env.reward_scales["self_proximity"]


def test_self_clearance_observation_is_each_checked_pair_scaled():
    env = envs.make("arm_reach_workspace", physics="mujoco", self_clearance_obs=True)
    pairs = env.observation_layout["self_clearance"]
    assert pairs.stop - pairs.start == len(env.scene.self_pairs) == 9
    s = env.reset(jax.random.PRNGKey(3))
    caps = env.chain.capsules(s.physics.qpos)
    want = np.clip(np.asarray(env.scene.self_pair_clearance(caps)), 0, 0.2) / 0.2
    np.testing.assert_allclose(np.asarray(s.obs[pairs]), want, atol=1e-6)
    with pytest.raises(ValueError, match="self_clearance_obs=true needs env.self_collision=true"):
        envs.make("arm_reach", self_clearance_obs=True, self_collision=False, self_guard=None)


def test_settle_needs_the_end_effector_to_stay_slow_within_the_radius():
    env = envs.make("arm_reach", physics="mujoco", success_mode="settle", settle_steps=3)
    q = np.asarray(env.scene.home)
    s = _state_at(env, q, env.chain.ee_pos(jnp.asarray(q)))  # the target where the hand rests
    step = jax.jit(env.step_episode)
    for i in range(3):
        s = step(s, jnp.zeros(6))
        assert float(s.metrics["reached"]) == 1.0 and float(s.metrics["ee_speed"]) < env.config.settle_speed
        assert float(s.metrics["success"]) == (1.0 if i == 2 else 0.0)
    # a touch-mode env ends at the first step within the radius
    touch = envs.make("arm_reach", physics="mujoco")
    t = jax.jit(touch.step_episode)(_state_at(touch, q, touch.chain.ee_pos(jnp.asarray(q))), jnp.zeros(6))
    assert float(t.metrics["success"]) == 1.0 and float(t.done) == 1.0


def test_the_hold_term_pays_each_slow_step_within_the_radius():
    env = envs.make("arm_reach", physics="mujoco", success_mode="settle",
                    reward_scales={"hold": 0.5, "arrival_speed": -1.0})
    q = np.asarray(env.scene.home)
    s = _state_at(env, q, env.chain.ee_pos(jnp.asarray(q)))
    step = jax.jit(env.step_episode)
    slow = step(s, jnp.zeros(6))
    assert float(slow.metrics["reward/hold"]) == 0.5
    assert abs(float(slow.metrics["reward/arrival_speed"]) + float(slow.metrics["ee_speed"])) < 1e-6
    fast = step(s.replace(info={**s.info, "prev_ee": s.info["prev_ee"] + jnp.array([0.01, 0.0, 0.0])}), jnp.zeros(6))
    assert float(fast.metrics["reward/hold"]) == 0.0 and float(fast.metrics["reward/arrival_speed"]) < -0.4
    # off by default: not even logged
    assert "reward/hold" not in jax.jit(envs.make("arm_reach", physics="mujoco").step_episode)(s, jnp.zeros(6)).metrics


def test_a_fast_pass_through_the_target_is_not_settled():
    env = envs.make("arm_reach", physics="mujoco", success_mode="settle")
    q = np.asarray(env.scene.home)
    s = _state_at(env, q, env.chain.ee_pos(jnp.asarray(q)))
    s = s.replace(info={**s.info, "prev_ee": s.info["prev_ee"] + jnp.array([0.01, 0.0, 0.0])})  # 0.5 m/s
    out = jax.jit(env.step_episode)(s, jnp.zeros(6))
    assert float(out.metrics["reached"]) == 1.0 and float(out.metrics["ee_speed"]) > 0.4
    assert float(out.metrics["success"]) == 0.0 and float(out.done) == 0.0


def test_workspace_starts_and_goals_are_valid_poses_of_the_whole_range(workspace_env):
    env = workspace_env
    s = env.reset_batch(jax.random.split(jax.random.PRNGKey(1), 500))
    for q in (s.physics.qpos, s.info["goal_qpos"]):
        caps = jax.vmap(env.chain.capsules)(q)
        assert bool(jnp.all(jax.vmap(env.scene.pose_clear)(caps)))
        assert float(jnp.min(jax.vmap(env.chain.ee_pos)(q)[:, 2])) >= env.config.min_target_height
    spread = np.asarray(s.physics.qpos).std(axis=0)
    assert spread.min() > 0.5 and spread.max() > 1.5  # the whole joint range, not home ± 0.1 rad
    assert env.config.episode_length == 200 and env.config.success_mode == "settle"


def test_the_curriculum_widens_the_workspace_from_home(workspace_env):
    env = workspace_env
    task = {**env.default_task(), "workspace_scale": jnp.asarray(0.25, jnp.float32)}
    keys = jax.random.split(jax.random.PRNGKey(1), 500)
    near = jax.jit(jax.vmap(lambda k: env.reset(k, task)))(keys)
    far = env.reset_batch(keys)
    home = np.asarray(env.scene.home)
    assert np.abs(np.asarray(near.physics.qpos) - home).max() <= 0.25 * 3.05 * 2 + 1e-5
    assert np.abs(np.asarray(far.physics.qpos) - home).max() > 2.0


def test_evaluation_reports_reach_speed_overshoot_and_collision_kinds(reach_env):
    env = envs.make("arm_reach", physics="mujoco", success_mode="settle", episode_length=30)

    def act(states, key):  # straight at the target, at full speed: it overshoots and never settles
        q = states.info["goal_qpos"][:, :6] - states.physics.ctrl
        return jnp.clip(q / env.step_size, -1.0, 1.0)

    out, _ = jax.jit(lambda k: rollout_episodes(env, act, k, 64))(jax.random.PRNGKey(3))
    summary = summarize(out)
    for key in ("reach_rate", "reach_speed_p50", "reach_speed_p95", "overshoot_p95", "reach_step_p50",
                "collision_table_rate", "collision_obstacle_rate", "collision_self_rate"):
        assert key in summary
    assert summary["reach_rate"] > 0.5 and summary["reach_speed_p50"] > env.config.settle_speed
    assert summary["collision_obstacle_rate"] == 0.0


def test_the_self_guard_holds_commands_into_the_arm_and_lets_it_back_out():
    env = envs.make("arm_reach", physics="mujoco", self_guard=0.01)
    clearance = jax.jit(env.self_clearance)

    def folded(angle):  # the forearm folding back onto the upper arm as joint 3 grows
        q = np.asarray(env.scene.home, np.float32).copy()
        q[2] = angle
        return q

    lo, hi = float(env.scene.home[2]), 3.0  # clear at home, colliding at 3.0
    for _ in range(30):  # the angle at which the links are 1.2 cm apart
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if float(clearance(jnp.asarray(folded(mid)))) > 0.012 else (lo, mid)
    s = _state_at(env, folded(lo), [0.3, 0.0, 0.5])
    step = jax.jit(env.step_episode)
    closer = np.eye(6, dtype=np.float32)[2]
    held = step(s, jnp.asarray(closer))
    assert float(held.metrics["self_guard"]) == 1.0
    np.testing.assert_array_equal(held.physics.ctrl, s.physics.ctrl)
    back = step(s, jnp.asarray(-closer))
    assert float(back.metrics["self_guard"]) == 0.0
    assert float(back.physics.ctrl[2]) < float(s.physics.ctrl[2])
    with pytest.raises(ValueError, match="self_guard=-0.1"):
        envs.make("arm_reach", physics="mujoco", self_guard=-0.1)
