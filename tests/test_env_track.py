"""The track family (armjax/envs/track/): `ArmTrack` plays a bank's planned
scenes, sees the plan ahead, adds the plan's increment to the policy's
action and fades the policy out after the plan; its settings are the
`track` group."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import envs
from armjax.envs.reach import ArmReach, ReachConfig
from armjax.envs.track import ArmTrack, ArmTrackConfig, TrackConfig, Tracking
from armjax.envs.track import bank as bank_lib
from armjax.planning import stack

SCENES = 4  # the `planned` fixture's (tests/conftest.py)


def _starts(env):
    """The first state of each bank scene, in order."""
    return jax.vmap(lambda k, i: env.reset(k, None, i))(jax.random.split(jax.random.PRNGKey(0), SCENES),
                                                        jnp.arange(SCENES))


def test_the_track_family_is_picked_by_the_preset():
    assert envs.FAMILIES["track"] == (ArmTrackConfig, ArmTrack) and envs.FAMILIES["reach"] == (ReachConfig, ArmReach)
    config = envs.make_config("arm_track_workspace")  # its family comes through arm_track's preset
    assert type(config) is ArmTrackConfig and config.family == "track"
    assert config.track.bank == "banks/arm_track_workspace.npz" and config.track.feedforward
    assert {"tracking", "progress"} <= set(config.reward_scales)
    reach = envs.make_config("arm_reach_obstacles")
    assert type(reach) is ReachConfig and not hasattr(reach, "track") and "tracking" not in reach.reward_scales
    with pytest.raises(ValueError, match="env.family='tracking'; choose one of reach, track"):
        envs.make_config("arm_reach", family="tracking")
    with pytest.raises(ValueError, match="unknown reward terms"):
        envs.make_config("arm_reach", reward_scales={"tracking": -1.0})


def test_track_settings_are_checked_where_they_are_set():
    with pytest.raises(ValueError, match="env.track.fade=0"):
        TrackConfig(feedforward=True, fade=0)
    with pytest.raises(ValueError, match=r"env.track.residual=0.0: must be \(0, 1\]"):
        TrackConfig(residual=0.0)
    with pytest.raises(ValueError, match="env.track.fade=5: needs env.track.feedforward=true"):
        TrackConfig(fade=5)
    with pytest.raises(ValueError, match=r"env.track.lookahead=\[0, 2\]"):
        TrackConfig(lookahead=(0, 2))


def test_the_tracking_part_reads_the_plan(track_env):
    """Its features, feed-forward and terms, against the bank functions it wraps."""
    env, plan = track_env, track_env.plan
    assert isinstance(plan, Tracking) and env.bank is plan.bank and plan.terms_on == ("tracking", "progress")
    s = env.reset(jax.random.PRNGKey(0), None, jnp.asarray(1))
    info, ctrl = s.info, s.physics.ctrl
    want = bank_lib.features(env.bank, info["scene"], info["step"], ctrl, env.step_size, (1, 2, 4, 8))
    np.testing.assert_array_equal(np.concatenate(plan.features(info, ctrl)), np.concatenate(want))
    np.testing.assert_allclose(s.obs[env.observation_layout["plan"]], np.concatenate(want[:-1]), atol=1e-6)
    a = jnp.full(6, 0.3)
    ff = bank_lib.feedforward(env.bank, info["scene"], info["step"], ctrl, env.step_size)
    np.testing.assert_allclose(plan.command(a, info, ctrl), np.clip(a + ff, -1, 1))
    terms = plan.terms(ctrl, dict(info), info["step"])
    assert list(terms) == ["tracking", "progress"] and float(terms["tracking"]) == 0.0  # on the plan's start


def test_a_track_task_needs_a_bank(tmp_path):
    with pytest.raises(ValueError, match="env.track.bank is null"):
        envs.make("arm_track", physics="mujoco", track={"bank": None})
    with pytest.raises(FileNotFoundError, match=r"env.track.bank='/nope.npz'.*python -m armjax plan bank"):
        envs.make("arm_track", physics="mujoco", track={"bank": "/nope.npz"})
    np.savez(tmp_path / "x.npz", start=np.zeros((2, 6)))
    with pytest.raises(ValueError, match=r"lacks \['goal_qpos', 'length', 'path', 'target'\]"):
        envs.make("arm_track", physics="mujoco", track={"bank": str(tmp_path / "x.npz")})


@pytest.mark.xdist_group("planned")  # one worker plans the bank (tests/test_stack.py)
def test_feedforward_replays_the_plan_with_a_zero_action_and_catches_up_after_a_push(planned):
    _, _, bank, _, path = planned
    plain = envs.make("arm_track", track={"bank": str(path), "feedforward": False, "fade": None})
    ff = envs.make("arm_track", track={"bank": str(path), "feedforward": True})
    start = _starts(ff)
    replay, zero = stack.open_loop(plain, bank), jnp.zeros((SCENES, 6))
    step_plain, step_ff = jax.jit(jax.vmap(plain.step_episode)), jax.jit(jax.vmap(ff.step_episode))
    a = b = start
    for _ in range(10):  # the same commanded targets: the plan's
        a, b = step_plain(a, replay(a, None)), step_ff(b, zero)
        np.testing.assert_allclose(np.asarray(b.physics.ctrl), np.asarray(a.physics.ctrl), atol=1e-5)
    # pushed off the plan at step 3, the zero action steers the targets back onto it
    pushed = jax.jit(jax.vmap(stack.Pushed(ff, at=3, delta=np.array([0.0, 0.1, -0.1, 0.0, 0.0, 0.0])).step_episode))
    s = start
    for _ in range(8):
        s = pushed(s, zero)
    on_plan = bank["path"][np.arange(SCENES), 8]
    np.testing.assert_allclose(np.asarray(s.physics.ctrl), on_plan, atol=1e-5)


@pytest.mark.xdist_group("planned")
def test_after_the_plan_the_policy_share_fades_and_the_targets_rest_on_the_goal(planned):
    _, _, bank, _, path = planned
    # a radius too small to end the episode by reaching
    fade = envs.make("arm_track", track={"bank": str(path), "feedforward": True, "fade": 5},
                     success={"radius": 1e-4})
    states = _starts(fade)
    step, push = jax.jit(jax.vmap(fade.step_episode)), jnp.full((SCENES, 6), 0.5)
    for _ in range(int(bank["length"].max()) + 5):  # a constant action the whole way
        states = step(states, push)
    goal = bank["path"][np.arange(SCENES), bank["length"] - 1]
    ended = np.asarray(states.info["step"]) == 0  # collided, and reset
    assert ended.sum() <= 1
    np.testing.assert_allclose(np.asarray(states.physics.ctrl)[~ended], goal[~ended], atol=1e-5)


@pytest.mark.xdist_group("planned")
def test_the_policy_share_bounds_how_far_the_targets_leave_the_plan(planned):
    _, _, bank, _, path = planned
    half = envs.make("arm_track", track={"bank": str(path), "feedforward": True, "residual": 0.5})
    states = _starts(half)
    step, full = jax.jit(jax.vmap(half.step_episode)), jnp.ones((SCENES, 6))
    for t in range(1, 6):  # the largest action: half a step ahead of the plan, no more
        states = step(states, full)
        off = np.abs(np.asarray(states.physics.ctrl) - bank["path"][:, t]) / np.asarray(half.step_size)
        assert off.max() <= 0.5 + 1e-4
