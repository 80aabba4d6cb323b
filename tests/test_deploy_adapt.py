"""Online adaptation (armjax/deploy/adapt.py): identification recovers known
mismatches from servo-rate traces, the fine-tune config randomises around the
estimate and starts from the run's policy, bad --mismatch strings fail clearly."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from armjax import envs
from armjax.deploy import adapt
from armjax.deploy.robot import Mismatch, Trace, apply_mismatch, servo_substeps

SERVO_DT, CTRL_DT = 0.002, 0.02


@pytest.fixture(scope="module")
def env():
    return envs.make("arm_reach", physics="chain")


def plain_trace(model: mujoco.MjModel, mismatch: Mismatch, step_size: np.ndarray, seed: int,
                steps: int = 40) -> Trace:
    """A servo-rate trace from a MuJoCo loop of its own: random target
    increments each policy step (as a policy's actions move the targets),
    the commands reaching the servos `latency` policy steps late, noisy readings."""
    m = apply_mismatch(model, mismatch)
    m.opt.timestep, substeps = servo_substeps(model.opt.timestep, SERVO_DT)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    target = rng.uniform(-0.8, 0.8, m.nu)
    d.qpos[:], d.ctrl[:] = target, target
    ticks = round(CTRL_DT / SERVO_DT)
    queue = [target.copy()] * (mismatch.latency * ticks)
    rows = []
    for _ in range(steps):
        target = target + rng.uniform(-1, 1, m.nu) * step_size
        for _ in range(ticks):
            q = d.qpos + mismatch.qpos_noise * rng.standard_normal(m.nu)
            v = d.qvel + mismatch.qvel_noise * rng.standard_normal(m.nu)
            rows.append((d.time, q.copy(), v.copy(), target.copy()))
            queue.append(target.copy())
            d.ctrl[:] = queue.pop(0)
            for _ in range(substeps):
                mujoco.mj_step(m, d)
    stamp, qpos, qvel, command = zip(*rows)
    return Trace(np.array(stamp), np.stack(qpos), np.stack(qvel), np.stack(command))


@pytest.mark.parametrize("true", [
    Mismatch(mass_scale=1.3, latency=2),
    Mismatch(mass_scale=0.75, damping_scale=1.5, latency=1),
    Mismatch(gain_scale=0.85, latency=0),
    Mismatch(mass_scale=1.2, latency=3, qpos_noise=0.005, qvel_noise=0.05),
    Mismatch(mass_scale=0.7, gain_scale=1.1, latency=2, qpos_noise=0.005, qvel_noise=0.05),
])
def test_identification_recovers_known_mismatches(env, true):
    step = np.asarray(env.step_size, np.float64)
    traces = [plain_trace(env.model, true, step, seed) for seed in range(4)]
    est, residual = adapt.identify(traces, env.model, ctrl_dt=CTRL_DT)
    assert est.latency == true.latency
    assert est.mass_scale == pytest.approx(true.mass_scale, rel=0.05)
    assert est.damping_scale == pytest.approx(true.damping_scale, rel=0.05)
    assert est.gain_scale == pytest.approx(true.gain_scale, rel=0.05)
    noisy = true.qpos_noise > 0
    # without sensor noise the re-simulation matches to float precision
    assert residual < (1e-2 if noisy else 1e-6)
    assert est.qpos_noise == pytest.approx(true.qpos_noise, rel=0.2, abs=1e-9)
    assert est.qvel_noise == pytest.approx(true.qvel_noise, rel=0.3, abs=1e-9)


def test_identification_from_simrobot_traces(env):
    """The same on the traces `SimRobot` logs (its latency queue, its noise)."""
    from armjax.deploy.robot import SimRobot

    true = Mismatch(mass_scale=1.25, latency=2, qpos_noise=0.002)
    rng = np.random.default_rng(0)
    traces = []
    for seed in range(3):
        robot = SimRobot(env.model, true, realtime=False, seed=seed)
        target = rng.uniform(-0.5, 0.5, env.model.nu)
        robot.reset(target)
        for _ in range(30):
            target = target + rng.uniform(-1, 1, env.model.nu) * np.asarray(env.step_size)
            for _ in range(robot.ticks_per_step):
                robot.command(target)
        traces.append(robot.trace())
    est, _ = adapt.identify(traces, env.model)
    assert est.latency == 2 and est.mass_scale == pytest.approx(1.25, rel=0.05)


def test_an_episode_is_recorded_at_the_servo_rate(env):
    """`record`'s loop: each policy step's targets (the task's command) sent
    for a policy period of servo ticks, the readings logged beside them."""
    from armjax.deploy.observe import TaskModel, scenes_from_states
    from armjax.deploy.robot import SimRobot
    from armjax.scenes import scene_set

    robot = SimRobot(env.model, Mismatch(latency=1), realtime=False)
    scene = scenes_from_states(scene_set(env, 1, 5))[0]
    trace = adapt._episode(robot, TaskModel(env), lambda obs: np.full(6, 0.3), scene, 4)
    k = robot.ticks_per_step
    assert trace.command.shape == (4 * k, 6) and np.allclose(np.diff(trace.stamp), SERVO_DT)
    first = np.clip(scene.start[:6] + 0.3 * np.asarray(env.step_size), env.joint_low, env.joint_high)
    np.testing.assert_allclose(trace.command[:k], np.broadcast_to(first, (k, 6)), atol=1e-6)
    np.testing.assert_allclose(trace.qpos[0], scene.start[:6], atol=1e-6)


def test_identification_rejects_unusable_traces(env):
    short = Trace(np.arange(5) * SERVO_DT, np.zeros((5, 6)), np.zeros((5, 6)), np.zeros((5, 6)))
    with pytest.raises(ValueError, match="too short"):
        adapt.identify([short], env.model)
    uneven = Trace(np.array([0.0, 0.002, 0.005]), np.zeros((3, 6)), np.zeros((3, 6)), np.zeros((3, 6)))
    with pytest.raises(ValueError, match="evenly spaced"):
        adapt.identify([uneven], env.model)
    with pytest.raises(ValueError, match="cannot fit.*fittable"):
        adapt.identify([short], env.model, fit=("mass",))


def test_parse_mismatch():
    assert adapt.parse_mismatch("mass_scale=1.3, latency=2") == Mismatch(mass_scale=1.3, latency=2)
    assert adapt.parse_mismatch("") == Mismatch()
    assert adapt.describe(adapt.parse_mismatch("latency=1,qpos_noise=0.01")) == "latency=1,qpos_noise=0.01"


@pytest.mark.parametrize("text, message", [
    ("mass=1.3", r"unknown mismatch key 'mass'; valid keys: mass_scale, damping_scale, .*latency"),
    ("mass_scale", r"expected key=value; valid keys: mass_scale"),
    ("mass_scale=heavy", r"mass_scale='heavy': not a number"),
    ("latency=1.5", r"latency='1.5': a whole number"),
    ("mass_scale=-1", r"must be finite and > 0"),
])
def test_bad_mismatch_strings_name_the_key(text, message):
    with pytest.raises(ValueError, match=message):
        adapt.parse_mismatch(text)


def test_bad_mismatch_on_the_command_line_is_one_clear_error(capsys):
    with pytest.raises(SystemExit) as exit_:
        adapt.adapt_cli(["runs/none", "--mismatch", "mass=1.3"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "unknown mismatch key 'mass'; valid keys: mass_scale" in err and "Traceback" not in err


def test_finetune_config_randomises_around_the_estimate(tmp_path):
    """The composed fine-tune: the run's own settings, init_from its
    directory, every fitted scale in estimate × [0.9, 1.1], the delay fixed at
    the estimate, the estimated sensor noise, no curriculum."""
    from armjax.artifacts import write_config
    from armjax.config import compose, to_dict

    saved = compose(["env=arm_reach_obstacles", "seed=3", "ppo.learning_rate=5e-4", "env.obstacles.proximity_margin=0.07",
                     f"runs_dir={tmp_path}", "run_name=src"])
    write_config(tmp_path / "src", to_dict(saved))
    estimate = Mismatch(mass_scale=1.3, gain_scale=0.9, latency=2, qpos_noise=0.004)
    cfg = adapt.finetune_config(tmp_path / "src", estimate, steps=2e6, run_name="ft")
    assert cfg.init_from == str(tmp_path / "src")
    robust = to_dict(cfg)["env"]["robust"]
    assert robust["mass_scale"] == pytest.approx([1.17, 1.43])
    assert robust["gain_scale"] == pytest.approx([0.81, 0.99])
    assert robust["damping_scale"] == pytest.approx([0.9, 1.1])
    assert robust["armature_scale"] is None  # not fitted: the run's own
    assert robust["action_delay"] == [2, 2]
    assert robust["obs_noise"]["qpos"] == pytest.approx(0.004)
    assert cfg.curriculum.stages == ()
    assert (cfg.ppo.total_env_steps, cfg.seed, cfg.run_name, cfg.runs_dir) == (2e6, 3, "ft", str(tmp_path))
    # everything else of the task and the trainer is the run's
    changed = {f"env.robust.{k}" for k in ("mass_scale", "gain_scale", "damping_scale", "action_delay", "obs_noise.qpos")}
    changed.add("ppo.total_env_steps")  # the fine-tune's own length
    flat_saved, flat_cfg = adapt._flat(to_dict(saved)), adapt._flat(to_dict(cfg))
    differ = {k for k in flat_saved if k.startswith(adapt.CARRIED) and flat_saved[k] != flat_cfg[k]}
    assert differ == changed
    wide = adapt.finetune_config(tmp_path / "src", estimate, steps=1e6, latency_spread=1, run_name="ft2")
    assert wide.env.robust.action_delay == (1, 3)


def test_arm_overrides_fix_the_dynamics():
    o = adapt.arm_overrides(Mismatch(mass_scale=1.3, latency=2, qvel_noise=0.05))["robust"]
    assert o["mass_scale"] == (1.3, 1.3) and o["damping_scale"] is None and o["action_delay"] == (2, 2)
    assert o["obs_noise"]["qvel"] == 0.05 and o["action_noise"] == 0.0
