"""The self-collision part (armjax/envs/reach/self_collision.py): the
clearances of the link pairs the ACM checks, their observation, the guard
that holds commands into the arm itself, and the self_proximity term."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import envs
from armjax.envs.reach import SelfCollisionConfig, self_collision


def test_each_sub_option_is_chosen_at_construction(reach_env):
    part = reach_env.self_collision  # arm_reach: guarded, not observed, no term
    assert isinstance(part, self_collision.SelfCollision) and len(part.pairs) == 9
    assert part.guard.__name__ == "_hold" and part.features({}) == [] and part.terms({}) == {}
    assert part.sizes() == {} and "self_clearance" not in reach_env.observation_layout
    unguarded = dataclasses.replace(reach_env.config, self_collision=SelfCollisionConfig(clearance_obs=True))
    other = self_collision.make(unguarded, reach_env.model, reach_env.chain)
    assert other.guard is self_collision.let_through and other.sizes() == {"self_clearance": 9}
    caps = reach_env.chain.capsules(reach_env.scene.home)
    geo = part.clearances(caps)
    assert float(geo["self"]) == float(geo["self_pairs"].min()) == float(part.clearance(caps)) > 0
    ctrl, held = self_collision.let_through(jnp.zeros(6), jnp.ones(6))
    np.testing.assert_array_equal(ctrl, np.ones(6))
    assert not bool(held)


def test_self_collision_settings_are_checked_where_they_are_set():
    with pytest.raises(ValueError, match="env.self_collision.guard=0.01: needs env.self_collision.enabled=true"):
        SelfCollisionConfig(enabled=False, guard=0.01)
    with pytest.raises(ValueError, match="env.self_collision.margin=-1.0: must be >= 0"):
        SelfCollisionConfig(margin=-1.0)


def test_a_self_colliding_pose_ends_the_episode_as_a_collision(reach_env, state_at):
    # the forearm folded back onto the upper arm
    q = np.asarray(reach_env.scene.home).copy()
    q[2] = 3.0
    caps = reach_env.chain.capsules(jnp.asarray(q))
    assert float(reach_env.self_collision.clearance(caps)) < 0
    s = state_at(reach_env, q, [0.3, 0.0, 0.5])
    out = jax.jit(reach_env.step_episode)(s, jnp.zeros(6))
    assert float(out.metrics["collision_self"]) == 1.0 and float(out.metrics["collision"]) == 1.0
    assert float(out.done) == 1.0 and float(out.metrics["success"]) == 0.0
    assert float(reach_env.self_clearance(jnp.asarray(q))) < 0


def test_self_collision_can_be_switched_off():
    env = envs.make("arm_reach", physics="mujoco", self_collision={"enabled": False, "guard": None})
    assert isinstance(env.self_collision, self_collision.NoSelfCollision) and env.self_collision.pairs == ()
    assert not np.isfinite(float(env.self_clearance(env.scene.home)))


def test_self_proximity_costs_only_within_its_margin(state_at):
    env = envs.make("arm_reach_workspace", physics="mujoco")
    assert env.reward_scales["self_proximity"] < 0 and "self_proximity" in env.reward_terms
    home = np.asarray(env.scene.home)
    near = home.copy()
    clearance = jax.jit(env.self_clearance)  # one compile, not one dispatch per op and pose
    # fold the forearm towards the upper arm until its links are 0-1 cm apart
    for angle in np.linspace(0.0, 3.0, 301):
        near[2] = angle
        gap = float(clearance(jnp.asarray(near)))
        if 0.0 < gap < env.config.self_collision.proximity_margin / 2:
            break
    else:
        pytest.fail("no pose found with links within half the margin")
    step = jax.jit(env.step_episode)
    target = env.chain.ee_pos(jnp.asarray(home)) + 0.3
    far = step(state_at(env, home, target), jnp.zeros(6)).metrics["reward/self_proximity"]
    close = step(state_at(env, near, target), jnp.zeros(6)).metrics["reward/self_proximity"]
    assert float(far) == 0.0
    assert float(close) < 0.5 * env.reward_scales["self_proximity"]


def test_self_clearance_observation_is_each_checked_pair_scaled():
    env = envs.make("arm_reach_workspace", physics="mujoco", self_collision={"clearance_obs": True})
    pairs = env.observation_layout["self_clearance"]
    assert pairs.stop - pairs.start == len(env.self_collision.pairs) == 9
    s = env.reset(jax.random.PRNGKey(3))
    caps = env.chain.capsules(s.physics.qpos)
    want = np.clip(np.asarray(env.self_collision.pair_clearance(caps)), 0, 0.2) / 0.2
    np.testing.assert_allclose(np.asarray(s.obs[pairs]), want, atol=1e-6)
    with pytest.raises(ValueError, match="clearance_obs=true needs env.self_collision.enabled=true"):
        envs.make("arm_reach", self_collision={"clearance_obs": True, "enabled": False, "guard": None})


def test_the_self_guard_holds_commands_into_the_arm_and_lets_it_back_out(state_at):
    env = envs.make("arm_reach", physics="mujoco", self_collision={"guard": 0.01})
    clearance = jax.jit(env.self_clearance)

    def folded(angle):  # the forearm folding back onto the upper arm as joint 3 grows
        q = np.asarray(env.scene.home, np.float32).copy()
        q[2] = angle
        return q

    lo, hi = float(env.scene.home[2]), 3.0  # clear at home, colliding at 3.0
    for _ in range(30):  # the angle at which the links are 1.2 cm apart
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if float(clearance(jnp.asarray(folded(mid)))) > 0.012 else (lo, mid)
    s = state_at(env, folded(lo), [0.3, 0.0, 0.5])
    step = jax.jit(env.step_episode)
    closer = np.eye(6, dtype=np.float32)[2]
    held = step(s, jnp.asarray(closer))
    assert float(held.metrics["self_guard"]) == 1.0
    np.testing.assert_array_equal(held.physics.ctrl, s.physics.ctrl)
    back = step(s, jnp.asarray(-closer))
    assert float(back.metrics["self_guard"]) == 0.0
    assert float(back.physics.ctrl[2]) < float(s.physics.ctrl[2])
    with pytest.raises(ValueError, match="env.self_collision.guard=-0.1: must be >= 0"):
        envs.make("arm_reach", physics="mujoco", self_collision={"guard": -0.1})
