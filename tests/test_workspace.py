"""Reach anywhere: workspace starts and targets, the curriculum that widens
them, and the evaluation's reach figures (self-collision and settling:
tests/test_env_self_collision.py, tests/test_env_success.py)."""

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


def test_workspace_starts_and_goals_are_valid_poses_of_the_whole_range(workspace_env):
    env = workspace_env
    s = env.reset_batch(jax.random.split(jax.random.PRNGKey(1), 500))
    for q in (s.physics.qpos, s.info["goal_qpos"]):
        caps = jax.vmap(env.chain.capsules)(q)
        assert bool(jnp.all(jax.vmap(env.scene.pose_clear)(caps)))
        assert float(jnp.min(jax.vmap(env.chain.ee_pos)(q)[:, 2])) >= env.config.min_target_height
    spread = np.asarray(s.physics.qpos).std(axis=0)
    assert spread.min() > 0.5 and spread.max() > 1.5  # the whole joint range, not home ± 0.1 rad
    assert env.config.episode_length == 200 and env.config.success.mode == "settle"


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
    env = envs.make("arm_reach", physics="mujoco", success={"mode": "settle"}, episode_length=30)

    def act(states, key):  # straight at the target, at full speed: it overshoots and never settles
        q = states.info["goal_qpos"][:, :6] - states.physics.ctrl
        return jnp.clip(q / env.step_size, -1.0, 1.0)

    out, _ = jax.jit(lambda k: rollout_episodes(env, act, k, 64))(jax.random.PRNGKey(3))
    summary = summarize(out)
    for key in ("reach_rate", "reach_speed_p50", "reach_speed_p95", "overshoot_p95", "reach_step_p50",
                "collision_table_rate", "collision_obstacle_rate", "collision_self_rate"):
        assert key in summary
    assert summary["reach_rate"] > 0.5 and summary["reach_speed_p50"] > env.config.success.settle_speed
    assert summary["collision_obstacle_rate"] == 0.0


