"""The robot side: the simulated arm, the log replayer and command shaping."""

import time
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import robots
from armjax.deploy import robot as rb
from armjax.deploy import shaping
from armjax.deploy.robot import JointState, LogReplayer, Mismatch, RobotFault, RobotInterface, SimRobot, Trace
from armjax.envs import robust
from armjax.envs.reach.config import ReachConfig
from armjax.mjcf import load_model

HOME = np.array([0.0, 0.1, 1.6, -0.13, -1.5708, 0.0])
STEP = np.array([0.05, -0.04, 0.05, 0.06, -0.06, 0.06])  # one large policy step on every joint
AUBO_LIMITS = robots.velocity_limits(load_model("scene_reach"))  # rad/s, from its URDF


@pytest.fixture(scope="module")
def model():
    return load_model("scene_reach")


def _robot(model, **kw):
    kw.setdefault("realtime", False)
    r = SimRobot(model, **kw)
    r.reset(HOME)
    return r


def _hold(r, q, ticks):
    """Commands `q` for `ticks` servo ticks; the true joint angles after each."""
    out = []
    for _ in range(ticks):
        r.command(q)
        out.append(r.true_state().qpos)
    return np.array(out)


# ------------------------------------------------------------------ SimRobot
def test_sim_robot_is_a_robot_interface_with_the_envs_control_period(model):
    r = _robot(model)
    assert isinstance(r, RobotInterface)
    assert rb.CTRL_DT == ReachConfig().ctrl_dt
    # the 4 ms model step does not divide the 2 ms servo period: halved to one step a tick
    assert (r.model.opt.timestep, r.substeps, r.ticks_per_step) == (0.002, 1, 10)
    assert model.opt.timestep == 0.004  # the caller's model is left alone
    with pytest.raises(ValueError, match="whole multiple"):
        SimRobot(model, servo_dt=0.003, realtime=False)


def test_sim_robot_settles_to_a_held_target(model):
    r = _robot(model)
    target = HOME + STEP
    q = _hold(r, target, 400)
    # within the servos' gravity sag (< 1 mrad) after 0.8 s, and at rest
    assert np.abs(q[-1] - target).max() < 1e-3
    assert np.abs(r.true_state().qvel).max() < 1e-3
    s = r.read()
    assert s.stamp == pytest.approx(0.8) and np.allclose(s.qpos, r.true_state().qpos)


def _env_joint_angles(env, steps):
    """(start qpos, the env's ctrl after each step, its qpos after each step)."""
    state = env.reset(jax.random.PRNGKey(3))
    step = jax.jit(env.step_episode)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, env.action_size)).astype(np.float32)
    ctrls, qs = [], []
    start = np.asarray(state.physics.qpos, np.float64)
    for a in actions:
        state = step(state, jnp.asarray(a))
        ctrls.append(np.asarray(state.physics.ctrl, np.float64))
        qs.append(np.asarray(state.physics.qpos, np.float64))
    return start, ctrls, np.array(qs)


def _sim_joint_angles(env, start, ctrls, servo_dt):
    r = SimRobot(env.model, servo_dt=servo_dt, ctrl_dt=env.config.ctrl_dt, realtime=False)
    r.reset(start)
    return np.array([_hold(r, c, r.ticks_per_step)[-1] for c in ctrls])


def test_nominal_sim_robot_matches_the_env_physics(reach_env):
    start, ctrls, env_q = _env_joint_angles(reach_env, 8)
    assert np.abs(env_q[-1] - start).max() > 0.1  # it moved
    # at the env's own 4 ms step: the same integration (float32 in the env)
    same = _sim_joint_angles(reach_env, start, ctrls, servo_dt=0.004)
    assert np.abs(same - env_q).max() < 1e-4
    # at the 2 ms servo period the integrator's discretisation differs a little
    fine = _sim_joint_angles(reach_env, start, ctrls, servo_dt=0.002)
    assert np.abs(fine - env_q).max() < 5e-3


def test_apply_mismatch_scales_the_fields_as_the_env_randomises_them(model):
    mm = Mismatch(mass_scale=1.3, damping_scale=0.7, armature_scale=1.5, gain_scale=0.8)
    config = types.SimpleNamespace(**{k: (getattr(mm, k),) * 2 for k in robust.DYNAMICS_OPTIONS})
    fields = robust.Dynamics(model, config).sample(jax.random.PRNGKey(0))
    scaled = rb.apply_mismatch(model, mm)
    for name, value in fields.items():
        np.testing.assert_allclose(getattr(scaled, name), np.asarray(value), rtol=1e-6, err_msg=name)
    assert scaled.body_mass[model.body("target").id] == model.body_mass[model.body("target").id]


def _covered(model, mismatch, joint=1, ticks=5):
    """The share of a 0.05 rad target step the shoulder covers in its first 10 ms."""
    r = _robot(model, mismatch=mismatch)
    target = HOME.copy()
    target[joint] += 0.05
    return (_hold(r, target, ticks)[-1, joint] - HOME[joint]) / 0.05


def test_a_heavier_or_softer_arm_lags_more(model):
    nominal = _covered(model, Mismatch())
    assert 0.2 < nominal < 0.9
    assert _covered(model, Mismatch(mass_scale=2.0)) < nominal - 0.03
    assert _covered(model, Mismatch(mass_scale=0.5)) > nominal + 0.01
    assert _covered(model, Mismatch(gain_scale=0.5)) < nominal - 0.1


@pytest.mark.parametrize("latency", [1, 2])
def test_latency_delays_the_response_by_its_servo_ticks(model, latency):
    late = _robot(model, mismatch=Mismatch(latency=latency))
    assert late.latency_ticks == 10 * latency
    target = HOME + STEP
    q_late = _hold(late, target, 60)
    # the same as a nominal arm told to hold the start for latency_ticks first
    for ticks, equal in ((late.latency_ticks, True), (late.latency_ticks - 1, False)):
        ref = _robot(model)
        q_ref = np.concatenate([_hold(ref, HOME, ticks), _hold(ref, target, 60 - ticks)])
        assert np.allclose(q_late, q_ref, atol=1e-12) == equal


def test_sensor_noise_has_the_configured_std(model):
    r = _robot(model, mismatch=Mismatch(qpos_noise=0.01, qvel_noise=0.05), seed=1)
    dq, dv = [], []
    for _ in range(1500):
        r.command(HOME)
        s, true = r.read(), r.true_state()
        dq.append(s.qpos - true.qpos)
        dv.append(s.qvel - true.qvel)
    assert np.std(dq) == pytest.approx(0.01, rel=0.05)
    assert np.std(dv) == pytest.approx(0.05, rel=0.05)
    assert abs(np.mean(dq)) < 1e-3


def test_realtime_pacing_keeps_time(model):
    r = _robot(model, realtime=True)
    t0 = time.perf_counter()
    _hold(r, HOME, 100)
    wall = time.perf_counter() - t0
    assert 0.2 <= wall < 0.35  # 100 ticks of 2 ms; loose: the CPU is shared
    assert r.timing()["ticks"] == 100
    assert r.now() >= r.read().stamp == pytest.approx(0.2)


def test_fault_hooks(model):
    r = _robot(model)
    _hold(r, HOME, 3)
    r.inject_fault("lost", ticks=2)
    assert r.read() is None
    r.command(HOME)
    assert r.read() is None
    r.command(HOME)
    assert r.read().stamp == pytest.approx(5 * 0.002)
    frozen = r.read()
    r.inject_fault("stale")
    _hold(r, HOME, 4)
    stale = r.read()
    assert stale.stamp == frozen.stamp and np.array_equal(stale.qpos, frozen.qpos)
    assert r.now() - stale.stamp == pytest.approx(4 * 0.002)
    r.inject_fault("raise", ticks=1)
    with pytest.raises(RobotFault):
        r.read()
    r.command(HOME)
    assert isinstance(r.read(), JointState)
    with pytest.raises(ValueError, match="choose one of"):
        r.inject_fault("melt")


def test_bad_commands_and_mismatches_raise_one_clear_error(model):
    r = _robot(model)
    with pytest.raises(ValueError, match="q_target must be 6 finite"):
        r.command(np.full(6, np.nan))
    with pytest.raises(ValueError, match="q_target must be 6 finite"):
        r.command(np.zeros(5))
    with pytest.raises(ValueError, match="mass_scale"):
        Mismatch(mass_scale=0.0)
    with pytest.raises(ValueError, match="latency"):
        Mismatch(latency=-1)
    with pytest.raises(ValueError, match="noise"):
        Mismatch(qpos_noise=-0.1)


def test_stop_holds_the_arm_where_it_is(model):
    r = _robot(model, mismatch=Mismatch(latency=1))
    _hold(r, HOME + STEP, 25)
    r.stop()
    held = r.true_state().qpos
    assert r.stopped and np.allclose(r.ctrl, held)  # the targets in flight are dropped
    q = _hold(r, HOME - STEP, 200)  # the next command releases the hold (a retreat after a stop)
    assert not r.stopped and np.abs(q[-1] - (HOME - STEP)).max() < 2e-3


def test_trace_logs_every_tick_and_the_replayer_gives_it_back(model, tmp_path):
    r = _robot(model, mismatch=Mismatch(qpos_noise=1e-3))
    for k in range(30):
        r.command(r.read().qpos + 0.01 * (k % 3))
    log = r.trace()
    assert log.qpos.shape == (30, 6) and log.command.shape == (30, 6)
    np.testing.assert_allclose(log.stamp, 0.002 * np.arange(30))
    log.save(tmp_path / "log.npz")
    replay = LogReplayer(tmp_path / "log.npz")
    assert isinstance(replay, RobotInterface) and len(replay) == 30
    for i in range(30):
        s = replay.read()
        assert s.stamp == log.stamp[i] and np.array_equal(s.qpos, log.qpos[i])
        replay.command(s.qpos + 0.01 * (i % 3))  # the same rule as above
    assert replay.read() is None  # the log is over
    np.testing.assert_array_equal(replay.commands(), log.command)
    replay.stop()
    assert replay.stopped


def test_a_robot_in_its_own_process_runs_on_its_own_clock(model):
    """ProcessRobot: the arm moves at the servo rate whether or not it is
    commanded; a target reaches it through shared memory; stop holds it;
    faults and the trace come through; close leaves nothing behind."""
    from multiprocessing.shared_memory import SharedMemory

    from armjax.deploy.remote import ProcessRobot

    with ProcessRobot(model) as r:
        assert isinstance(r, RobotInterface)
        r.reset(HOME)
        first = r.read()
        time.sleep(0.1)
        later = r.read()
        assert later.stamp - first.stamp >= 0.04  # ticking without commands
        np.testing.assert_allclose(later.qpos, HOME, atol=1e-3)  # at rest, holding the pose
        target = HOME + STEP
        deadline = time.perf_counter() + 1.0
        while time.perf_counter() < deadline:
            r.command(target)
            time.sleep(0.002)
        np.testing.assert_allclose(r.read().qpos, target, atol=5e-3)
        r.stop()
        time.sleep(0.05)
        held = r.read().qpos
        time.sleep(0.1)
        np.testing.assert_allclose(r.read().qpos, held, atol=1e-4)
        r.inject_fault("lost", None)
        time.sleep(0.01)
        assert r.read() is None
        r.inject_fault("raise", None)
        time.sleep(0.01)
        with pytest.raises(RobotFault):
            r.read()
        r.clear_fault()
        assert len(r.trace().stamp) >= 100
        name = r._shm.name
    with pytest.raises(FileNotFoundError):
        SharedMemory(name=name)


def test_obstacles_and_clearance(model):
    r = _robot(model)
    assert r.clearance() == np.inf
    ee = r.data.site("ee_site").xpos.copy()
    obstacles = {"center": np.array([ee, [2.0, 2.0, 2.0], ee]), "half_axis": np.zeros((3, 3)),
                 "radius": np.array([0.05, 0.05, 0.05]), "active": np.array([True, True, False])}
    r.set_obstacles(obstacles)
    assert r.clearance() < 0  # a sphere around the end effector
    obstacles["center"][0] = ee + [0.0, 0.0, 0.5]
    obstacles["half_axis"][0] = [0.0, 0.1, 0.0]  # a capsule above it
    r.set_obstacles(obstacles)
    assert 0.2 < r.clearance() < 0.5
    r.set_obstacles(None)
    assert r.clearance() == np.inf


# ------------------------------------------------------------------ shaping
def _finite_differences(q, dt):
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    return v, a, np.diff(a, axis=0) / dt


@pytest.mark.parametrize("follow, arrival, amax, jmax", [(False, 1.0, 30.0, 1000.0), (True, 1.0, 30.0, 1000.0),
                                                        (True, 0.5, 640.0, 1.6e5)])
def test_ruckig_stays_within_its_limits_and_reaches_the_target(follow, arrival, amax, jmax):
    vmax = np.array([3.14, 3.14, 3.14, 2.6, 2.6, 2.6])
    s = shaping.RuckigShaper(6, 0.002, vmax, amax, jmax, follow=follow, arrival=arrival)
    s.reset(HOME)
    rng = np.random.default_rng(0)
    target, q = HOME.copy(), [HOME]
    for _ in range(50):  # random policy-sized steps at 50 Hz
        target = target + rng.uniform(-1, 1, 6) * vmax * 0.02
        s.set_target(target)
        q += [s.next() for _ in range(10)]
    q += [s.next() for _ in range(300)]
    v, a, j = _finite_differences(np.array(q), 0.002)
    assert (np.abs(v) <= vmax * (1 + 1e-6)).all()
    assert np.abs(a).max() <= amax * (1 + 1e-6) and np.abs(j).max() <= jmax * (1 + 1e-6)
    np.testing.assert_allclose(q[-1], target, atol=1e-9)
    np.testing.assert_allclose(s.state[1], 0.0, atol=1e-9)


def _stream(shaper, targets, ticks=10, tail=0):
    """Plays targets one a policy period (`ticks` servo ticks); the setpoints."""
    q = []
    for target in targets:
        shaper.set_target(target)
        q += [shaper.next() for _ in range(ticks)]
    return np.array(q + [shaper.next() for _ in range(tail)])


def test_ruckig_follows_a_steady_stream_at_its_speed_and_ends_at_rest_on_its_last_target():
    vmax, speed, step = np.full(6, 3.14 * 1.2), np.array([3.14, -3.14, 1.0, 0.0, 2.6, -0.5]), 0.02
    targets = HOME + speed * step * np.arange(1, 41)[:, None]
    for arrival in (1.0, 0.5):
        s = shaping.RuckigShaper(6, 0.002, vmax, 640.0, 1.6e5, arrival=arrival)
        s.reset(HOME)
        q = _stream(s, targets, tail=200)
        v = np.diff(q, axis=0) / 0.002
        # past the start-up, no stop-and-go: the stream's own speed at every tick, `arrival` x period behind
        np.testing.assert_allclose(v[100:390], np.broadcast_to(speed, (290, 6)), atol=1e-6)
        np.testing.assert_allclose(q[390 - 1 + round(10 * arrival)], targets[39], atol=1e-9)
        # the stream stops: brake, come back, rest on the last target, the overshoot within the braking distance
        np.testing.assert_allclose(q[-1], targets[-1], atol=1e-9)
        np.testing.assert_allclose(s.state[1], 0.0, atol=1e-9)
        overshoot = np.abs(q - targets[-1]).max(axis=0, where=np.arange(len(q))[:, None] >= 400, initial=0)
        assert (overshoot <= np.abs(speed) * (1 - arrival) * step + speed ** 2 / 640 + 0.01).all()


def test_ruckig_not_following_stops_at_every_target():
    s = shaping.RuckigShaper(6, 0.002, np.full(6, 3.14), 640.0, 1.6e5, follow=False)
    s.reset(HOME)
    targets = HOME + 0.02 * np.arange(1, 6)[:, None]  # small steps: each reachable from rest within a period
    q = _stream(s, targets)
    np.testing.assert_allclose(q[9::10], targets, atol=1e-9)
    np.testing.assert_allclose(q[9::10] - q[8::10], 0.0, atol=1e-9)


def test_exponential_filter_and_no_shaping_behave_as_stated():
    f = shaping.ExponentialFilter(6, alpha=0.25)
    f.reset(HOME)
    f.set_target(HOME + STEP)
    q = np.array([f.next() for _ in range(3)])
    for k in range(3):  # the gap shrinks by (1 - alpha) a tick
        np.testing.assert_allclose(q[k], HOME + STEP * (1 - 0.75 ** (k + 1)))
    n = shaping.NoShaping(6)
    n.reset(HOME)
    assert np.array_equal(n.next(), HOME)
    n.set_target(HOME + STEP)
    assert all(np.array_equal(n.next(), HOME + STEP) for _ in range(10))


def test_make_shaper_follows_the_config():
    limits = AUBO_LIMITS
    r = shaping.make_shaper(shaping.ShapingConfig(), limits, 0.002)
    assert isinstance(r, shaping.RuckigShaper) and r.follow and r.arrival == shaping.ShapingConfig().arrival
    np.testing.assert_allclose(r.max_velocity, np.asarray(limits) * shaping.ShapingConfig().velocity_margin)
    assert r.max_jerk[0] == shaping.ShapingConfig().max_jerk
    assert not shaping.make_shaper(shaping.ShapingConfig(follow=False), limits, 0.002).follow
    assert isinstance(shaping.make_shaper(shaping.ShapingConfig(kind="none"), limits, 0.002), shaping.NoShaping)
    e = shaping.make_shaper(shaping.ShapingConfig(kind="exponential", alpha=0.5), limits, 0.002)
    assert isinstance(e, shaping.ExponentialFilter) and e.alpha == 0.5


@pytest.mark.parametrize("bad, match", [
    ({"kind": "spline"}, r"kind='spline'; choose one of \('ruckig', 'exponential', 'none'\)"),
    ({"max_acceleration": 0.0}, "max_acceleration=0.0 must be a finite number > 0"),
    ({"max_jerk": float("inf")}, "max_jerk=inf must be a finite number > 0"),
    ({"alpha": 1.5}, "alpha=1.5: need 0 < alpha <= 1"),
    ({"max_velocity": (1.0, -1.0)}, "max_velocity=.*one value > 0 per joint"),
    ({"arrival": 0.0}, "arrival=0.0: need 0 < arrival <= 1"),
    ({"velocity_margin": -1.0}, "velocity_margin=-1.0 must be a finite number > 0"),
])
def test_bad_shaping_configs_raise_one_clear_error(bad, match):
    with pytest.raises(ValueError, match=match):
        shaping.ShapingConfig(**bad)


def test_bad_shaper_arguments_raise_one_clear_error():
    with pytest.raises(ValueError, match="has 2 entries, the arm has 6"):
        shaping.make_shaper(shaping.ShapingConfig(max_velocity=(1.0, 1.0)), AUBO_LIMITS, 0.002)
    with pytest.raises(ValueError, match="max_jerk"):
        shaping.RuckigShaper(6, 0.002, 1.0, 1.0, [1.0, 2.0])
    with pytest.raises(ValueError, match="target must be 6 finite"):
        shaping.NoShaping(6).set_target(np.zeros(3))
    with pytest.raises(ValueError, match="arrival=1.5: need 0 < arrival <= 1"):
        shaping.RuckigShaper(6, 0.002, 1.0, 1.0, 1.0, arrival=1.5)
