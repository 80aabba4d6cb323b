"""The success modes (armjax/envs/reach/success.py): "touch" succeeds at the
first step within the radius, "settle" after a streak of slow steps there;
the settle shaping terms ("hold", "arrival_speed") in either mode."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import envs
from armjax.envs.reach import SuccessConfig, success


def test_the_modes_judge_a_streak():
    scales = {"hold": 0.5, "arrival_speed": 0.0}
    touch, settle = (success.make(SuccessConfig(mode=m, settle_steps=2), scales) for m in ("touch", "settle"))
    assert type(touch) is success.Touch and type(settle) is success.Settle and settle.terms_on == ("hold",)
    info = {"settled": jnp.zeros((), jnp.int32)}
    yes, slow, fast = jnp.asarray(True), jnp.asarray(0.01), jnp.asarray(0.5)
    assert bool(touch.judge(yes, fast, dict(info)))  # touch: at once, at any speed
    assert not bool(settle.judge(yes, slow, info)) and int(info["settled"]) == 1
    assert not bool(settle.judge(yes, fast, info)) and int(info["settled"]) == 0  # too fast: the streak restarts
    settle.judge(yes, slow, info)
    assert bool(settle.judge(yes, slow, info))
    assert {k: float(v) for k, v in settle.terms(yes, slow).items()} == {"hold": 1.0}
    with pytest.raises(ValueError, match="env.success.mode='hover'; choose one of touch, settle"):
        SuccessConfig(mode="hover")


def test_settle_needs_the_end_effector_to_stay_slow_within_the_radius(state_at):
    env = envs.make("arm_reach", physics="mujoco", success={"mode": "settle", "settle_steps": 3})
    q = np.asarray(env.scene.home)
    s = state_at(env, q, env.chain.ee_pos(jnp.asarray(q)))  # the target where the hand rests
    step = jax.jit(env.step_episode)
    for i in range(3):
        s = step(s, jnp.zeros(6))
        assert float(s.metrics["reached"]) == 1.0 and float(s.metrics["ee_speed"]) < env.config.success.settle_speed
        assert float(s.metrics["success"]) == (1.0 if i == 2 else 0.0)
    # a touch-mode env ends at the first step within the radius
    touch = envs.make("arm_reach", physics="mujoco")
    t = jax.jit(touch.step_episode)(state_at(touch, q, touch.chain.ee_pos(jnp.asarray(q))), jnp.zeros(6))
    assert float(t.metrics["success"]) == 1.0 and float(t.done) == 1.0


def test_the_hold_term_pays_each_slow_step_within_the_radius(state_at):
    env = envs.make("arm_reach", physics="mujoco", success={"mode": "settle"},
                    reward_scales={"hold": 0.5, "arrival_speed": -1.0})
    q = np.asarray(env.scene.home)
    s = state_at(env, q, env.chain.ee_pos(jnp.asarray(q)))
    step = jax.jit(env.step_episode)
    slow = step(s, jnp.zeros(6))
    assert float(slow.metrics["reward/hold"]) == 0.5
    assert abs(float(slow.metrics["reward/arrival_speed"]) + float(slow.metrics["ee_speed"])) < 1e-6
    fast = step(s.replace(info={**s.info, "prev_ee": s.info["prev_ee"] + jnp.array([0.01, 0.0, 0.0])}), jnp.zeros(6))
    assert float(fast.metrics["reward/hold"]) == 0.0 and float(fast.metrics["reward/arrival_speed"]) < -0.4
    # off by default: not even logged
    assert "reward/hold" not in jax.jit(envs.make("arm_reach", physics="mujoco").step_episode)(s, jnp.zeros(6)).metrics


def test_a_fast_pass_through_the_target_is_not_settled(state_at):
    env = envs.make("arm_reach", physics="mujoco", success={"mode": "settle"})
    q = np.asarray(env.scene.home)
    s = state_at(env, q, env.chain.ee_pos(jnp.asarray(q)))
    s = s.replace(info={**s.info, "prev_ee": s.info["prev_ee"] + jnp.array([0.01, 0.0, 0.0])})  # 0.5 m/s
    out = jax.jit(env.step_episode)(s, jnp.zeros(6))
    assert float(out.metrics["reached"]) == 1.0 and float(out.metrics["ee_speed"]) > 0.4
    assert float(out.metrics["success"]) == 0.0 and float(out.done) == 0.0
