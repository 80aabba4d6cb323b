"""The robot-side policy cycle's stages, each alone in a tight loop: where the time goes.

    python benchmarks/deploy_stages.py [--env arm_reach_obstacles] [--calls 5000] [--runtime onnx]

No trained run and no robot: a freshly initialised policy (latency does not
depend on training) exported to ONNX / NumPy, the task model, the NumPy
safety checker and the Ruckig shaper of `armjax.deploy`, fed the held-out
scenes' start poses and random actions. Per stage, per call: p50 / p99 /
max (µs), the garbage collector off. `benchmarks/deploy.py`'s latency
section measures the same stages inside the paced loop, beside a simulated
arm in its own process; this one says what each costs by itself.
Writes `results/deploy_stages-<machine>.json` with `--write`.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import gc  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from armjax import envs, safety, scenes  # noqa: E402
from armjax.deploy import export  # noqa: E402
from armjax.deploy.numpy_policy import NumpyPolicy, OnnxPolicy  # noqa: E402
from armjax.deploy.observe import TaskModel, scenes_from_states  # noqa: E402
from armjax.deploy.shaping import ShapingConfig, make_shaper  # noqa: E402
from benchmarks.common import print_table, write_results  # noqa: E402
from benchmarks.deploy_inference import untrained_run  # noqa: E402

STAGES = ("judge", "observe", "infer", "command", "check", "shape", "cycle")


def _policy(env, runtime: str, tmp: Path):
    run = untrained_run(env, "continuous", (256, 256))
    if runtime == "onnx":
        return OnnxPolicy(export.export_onnx(run, tmp / "p.onnx"))
    return NumpyPolicy(export.export_numpy(run, tmp / "p.npz"))


def _linear_planner(env):
    """A stand-in plan for a tracking task: start to goal in a straight line."""
    return lambda scene: np.linspace(scene.start, scene.goal_qpos, env.episode_length // 2)


def time_stages(env, runtime: str, calls: int, tmp: Path, seed: int = 0) -> dict[str, np.ndarray]:
    """Per-stage durations (µs) of `calls` policy cycles, scene after scene."""
    task = TaskModel(env, _linear_planner(env) if getattr(env, "bank", None) is not None else None)
    policy, checker = _policy(env, runtime, tmp), safety.SafetyChecker(env)
    shaper = make_shaper(ShapingConfig(), env.velocity_limits, 0.002)
    scene_list = scenes_from_states(scenes.scene_set(env, 32))
    rng = np.random.default_rng(seed)
    out = {s: np.empty(calls) for s in STAGES}
    clock, i, step = time.perf_counter_ns, 0, env.episode_length
    gc.disable()
    try:
        while i < calls:
            if step >= 40:
                scene = scene_list[i % len(scene_list)]
                task.start(scene)
                q, v, ctrl, act, step = (np.array(scene.start, np.float64), np.zeros(len(scene.start)),
                                         np.array(scene.start, np.float64), np.zeros(env.action_size), 0)
                shaper.reset(ctrl)
            t0 = clock()
            task.judge(q, step)
            t1 = clock()
            obs = task.observe(q, v, ctrl, act, step)
            t2 = clock()
            action = policy(obs)
            t3 = clock()
            # random actions: the checker's rules fire as they do on the robot now and then
            target = task.command(ctrl, rng.uniform(-1.2, 1.2, env.action_size), step)
            t4 = clock()
            safe, _ = checker.check(q, v, ctrl, target, task.obstacles)
            t5 = clock()
            shaper.set_target(safe)
            setpoint = shaper.next()
            t6 = clock()
            for k, (a, b) in enumerate(((t0, t1), (t1, t2), (t2, t3), (t3, t4), (t4, t5), (t5, t6), (t1, t6))):
                out[STAGES[k]][i] = (b - a) / 1e3
            # the arm lags its setpoint: it moves most of the way
            v = (setpoint - q) / 0.02 * 0.5
            q, ctrl, act, step, i = q + 0.5 * (setpoint - q), np.asarray(safe, np.float64), action, step + 1, i + 1
    finally:
        gc.enable()
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", nargs="+", default=["arm_reach_obstacles"])
    p.add_argument("--runtime", default="onnx", choices=("onnx", "numpy"))
    p.add_argument("--calls", type=int, default=5000)
    p.add_argument("--write", action="store_true")
    p.add_argument("--tag", default=None)
    args = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.env:
            env = envs.make(name, physics="mujoco")
            time_stages(env, args.runtime, 500, Path(tmp))  # warm-up: compiled kernels, caches
            t = time_stages(env, args.runtime, args.calls, Path(tmp))
            for stage in STAGES:
                rows.append({"env": name, "stage": stage, "p50_us": float(np.percentile(t[stage], 50)),
                             "p99_us": float(np.percentile(t[stage], 99)), "max_us": float(t[stage].max())})
    load = os.getloadavg()[0]
    print_table(rows)
    print(f"load average {load:.2f} (1 min)")
    if args.write:
        write_results("deploy_stages", rows, {**vars(args), "load_average_1min": load}, tag=args.tag)


if __name__ == "__main__":
    main()
