"""What command shaping does to the arm's motion, and what it costs a servo tick.

    python benchmarks/shaping.py                    # ShapingConfig's defaults, 300 policy steps a sequence
    python benchmarks/shaping.py --max-jerk 5e4 --arrival 1.0 --alpha 0.1

Two sequences of policy targets at 50 Hz, each played on the nominal
`SimRobot` (MuJoCo C at the 500 Hz servo rate, the env's model) through each
shaper (`none`: the target held for the policy step, as in the env;
`ruckig`; `exponential`):

  random  targets that move by uniform(-1, 1) x the env's largest step per
          policy step (velocity_limits x ctrl_dt): a policy at its harshest;
  reach   what a trained policy's targets look like: full-speed travel to a
          goal pose (actions saturated at ±1), then small corrections near it,
          a new goal every 2 s.

Per (sequence, shaper): the peak |acceleration| and |jerk| over joints and
time of the commanded setpoints (finite differences at the servo rate) and
of the measured motion (differences of the simulated joint velocity), how
far the shaped arm strays from the unshaped one (RMS and max, rad: what the
policy did not train with), and the robot-side cycle (read + shaper +
command, p50 / p99 µs) with the per-call time of `set_target` and `next`.
Results go to `benchmarks/results/shaping-<machine>.json`, a plot of one
joint's commanded position / velocity / acceleration beside it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from armjax import envs  # noqa: E402
from armjax.deploy.robot import SERVO_DT, SimRobot  # noqa: E402
from armjax.deploy.shaping import SHAPERS, ShapingConfig, make_shaper  # noqa: E402
from benchmarks.common import RESULTS_DIR, machine_tag, print_table, write_results  # noqa: E402

HOME = np.array([0.0, 0.1, 1.6, -0.13, -1.5708, 0.0])


def random_targets(rng: np.random.Generator, steps: int, step_size: np.ndarray, lo, hi) -> np.ndarray:
    """(steps, nu) targets moving by uniform(-1, 1) x step_size a policy step."""
    out, q = [], HOME.copy()
    for _ in range(steps):
        q = np.clip(q + rng.uniform(-1, 1, q.shape) * step_size, lo, hi)
        out.append(q)
    return np.array(out)


def reach_targets(rng: np.random.Generator, steps: int, step_size: np.ndarray, lo, hi,
                  goal_every: int = 100) -> np.ndarray:
    """(steps, nu) policy-like targets: saturated travel to a goal, then small
    noisy corrections (a proportional policy with action noise), new goals
    every `goal_every` steps within ±0.8 rad of home."""
    out, q = [], HOME.copy()
    for k in range(steps):
        if k % goal_every == 0:
            goal = np.clip(HOME + rng.uniform(-0.8, 0.8, q.shape), lo, hi)
        action = np.clip(0.5 * (goal - q) / step_size + rng.normal(0, 0.1, q.shape), -1, 1)
        q = np.clip(q + action * step_size, lo, hi)
        out.append(q)
    return np.array(out)


def play(env, shaper, targets: np.ndarray) -> dict[str, np.ndarray]:
    """Plays `targets` through `shaper` on a nominal SimRobot; what was
    commanded and measured each servo tick, and the per-call times (s)."""
    robot = SimRobot(env.model, servo_dt=SERVO_DT, ctrl_dt=env.config.ctrl_dt, realtime=False)
    robot.reset(HOME)
    shaper.reset(HOME)
    # row 0: the arm at rest at the start, so the first step counts too
    start = robot.true_state()
    cmd, qpos, qvel, t_set, t_next, t_cycle = [HOME.copy()], [start.qpos], [start.qvel], [], [], []
    clock = time.perf_counter
    for target in targets:
        for tick in range(robot.ticks_per_step):
            t0 = clock()
            robot.read()
            if tick == 0:
                shaper.set_target(target)
                t_set.append(clock() - t0)
            t1 = clock()
            q = shaper.next()
            t_next.append(clock() - t1)
            robot.command(q)
            t_cycle.append(clock() - t0)
            s = robot.true_state()
            cmd.append(q), qpos.append(s.qpos), qvel.append(s.qvel)
    return {"command": np.array(cmd), "qpos": np.array(qpos), "qvel": np.array(qvel),
            "set_target_s": np.array(t_set), "next_s": np.array(t_next), "cycle_s": np.array(t_cycle)}


def derivatives(q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    return v, a, np.diff(a, axis=0) / dt


def row(sequence: str, kind: str, out: dict, unshaped: dict, dt: float) -> dict:
    """The table row of one (sequence, shaper) play."""
    _, a_cmd, j_cmd = derivatives(out["command"], dt)
    a_meas = np.diff(out["qvel"], axis=0) / dt
    j_meas = np.diff(a_meas, axis=0) / dt
    gap = out["qpos"] - unshaped["qpos"]

    def us(x, p):
        return float(np.percentile(x, p) * 1e6)

    return {
        "sequence": sequence, "shaper": kind,
        "cmd_acc_peak": float(np.abs(a_cmd).max()), "cmd_jerk_peak": float(np.abs(j_cmd).max()),
        "meas_acc_peak": float(np.abs(a_meas).max()), "meas_jerk_peak": float(np.abs(j_meas).max()),
        "gap_rms_rad": float(np.sqrt((gap ** 2).mean())), "gap_max_rad": float(np.abs(gap).max()),
        "cycle_p50_us": us(out["cycle_s"], 50), "cycle_p99_us": us(out["cycle_s"], 99),
        "set_target_p50_us": us(out["set_target_s"], 50), "set_target_p99_us": us(out["set_target_s"], 99),
        "next_p50_us": us(out["next_s"], 50), "next_p99_us": us(out["next_s"], 99),
    }


def add_reductions(rows: list[dict]) -> None:
    """Unshaped peak jerk / this shaper's, commanded and measured, per sequence."""
    base = {r["sequence"]: r for r in rows if r["shaper"] == "none"}
    for r in rows:
        b = base[r["sequence"]]
        r["cmd_jerk_reduction"] = b["cmd_jerk_peak"] / r["cmd_jerk_peak"]
        r["meas_jerk_reduction"] = b["meas_jerk_peak"] / r["meas_jerk_peak"]


def plot(plays: dict[str, dict], dt: float, out: Path, seconds: float = 1.2) -> None:
    """One joint's commanded position, velocity and acceleration, per shaper:
    the joint that travels furthest in the first `seconds`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = int(seconds / dt)
    travel = plays["none"]["command"][:n]
    joint = int(np.argmax(np.abs(travel - travel[0]).max(axis=0)))
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for kind, p in plays.items():
        q = p["command"][:n, joint]
        v, a, _ = derivatives(q[:, None], dt)
        t = np.arange(n) * dt
        style = {"lw": 1.0 if kind == "none" else 1.6, "label": kind}
        axes[0].plot(t, q, **style)
        axes[1].plot(t[1:], v[:, 0], **style)
        axes[2].plot(t[2:], a[:, 0], **style)
    axes[0].set_ylabel("position (rad)")
    axes[1].set_ylabel("velocity (rad/s)")
    axes[2].set_ylabel("acceleration (rad/s²)")
    axes[2].set_yscale("symlog", linthresh=10, linscale=0.5)
    axes[2].set_xlabel("time (s)")
    axes[0].set_title(f"joint {joint + 1} commanded setpoints (reach sequence, 500 Hz)")
    axes[0].legend(loc="best")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=300, help="policy steps a sequence")
    p.add_argument("--max-acceleration", type=float, default=ShapingConfig.max_acceleration)
    p.add_argument("--max-jerk", type=float, default=ShapingConfig.max_jerk)
    p.add_argument("--arrival", type=float, default=ShapingConfig.arrival,
                   help="ruckig: the share of the policy period by which each target is passed")
    p.add_argument("--alpha", type=float, default=ShapingConfig.alpha, help="exponential filter")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tag", default=None)
    args = p.parse_args(argv)
    env = envs.make("arm_reach", physics="mujoco")
    c = env.config
    step_size = np.asarray(env.velocity_limits) * c.ctrl_dt
    lo, hi = np.asarray(env.joint_low), np.asarray(env.joint_high)
    rng = np.random.default_rng(args.seed)
    sequences = {"random": random_targets(rng, args.steps, step_size, lo, hi),
                 "reach": reach_targets(rng, args.steps, step_size, lo, hi)}
    configs = {k: ShapingConfig(kind=k, max_acceleration=args.max_acceleration, max_jerk=args.max_jerk,
                                arrival=args.arrival, alpha=args.alpha) for k in ("none", "ruckig", "exponential")}
    assert set(configs) == set(SHAPERS)
    rows, plays = [], {}
    for name, targets in sequences.items():
        outs = {k: play(env, make_shaper(cfg, env.velocity_limits, SERVO_DT), targets) for k, cfg in configs.items()}
        rows += [row(name, k, o, outs["none"], SERVO_DT) for k, o in outs.items()]
        if name == "reach":
            plays = outs
    add_reductions(rows)
    print_table(rows)
    tag = args.tag or machine_tag()
    plot(plays, SERVO_DT, RESULTS_DIR / f"shaping-{tag}.png")
    write_results("shaping", rows, {**vars(args), "servo_dt": SERVO_DT, "ctrl_dt": c.ctrl_dt,
                                    "velocity_limits": list(env.velocity_limits)}, tag=tag)
    return 0


if __name__ == "__main__":
    sys.exit(main())
