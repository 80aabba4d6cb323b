"""One observation at a time through an exported policy: ONNX Runtime and NumPy, every action space.

    python benchmarks/deploy_inference.py                          # all spaces, 256-256 trunk
    python benchmarks/deploy_inference.py --spaces continuous --calls 50000

For each space: a policy with random parameters (latency does not depend
on training) on `--env`, exported with `armjax.deploy` to `.onnx` and `.npz`,
then `--calls` single-observation calls of `OnnxPolicy` (one intra-op
thread, I/O bound once) and of `NumpyPolicy`, each timed alone with
`perf_counter_ns`, cycling through held-out observations. The garbage
collector is off while timing, as in a real-time control loop. Reported:
p50 / p99 / max per call (µs) and the op count of the program. Goals on the
2-core CPU for the 256-256 trunk: p99 <= 20 µs (ONNX), <= 15 µs (NumPy).
Writes `results/deploy_inference-<machine>.json`.
"""

from __future__ import annotations

import os

# one BLAS thread: a robot's control loop owns its core, and a pool's wake-ups cost more than these products
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import gc
import sys
import tempfile
import time
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from armjax import envs, scenes, spaces  # noqa: E402
from armjax.artifacts import Run  # noqa: E402
from armjax.deploy import NumpyPolicy, OnnxPolicy, export_numpy, export_onnx, policy_program  # noqa: E402
from armjax.normalize import RunningStats  # noqa: E402
from armjax.ppo import PPOConfig, make_train  # noqa: E402
from benchmarks.common import print_table, write_results  # noqa: E402

GOALS_US = {"onnx_p99": 20.0, "numpy_p99": 15.0}


def untrained_run(env, space_name: str, hidden: tuple[int, ...], seed: int = 0) -> Run:
    """A Run of a freshly initialised policy with a non-trivial normalizer."""
    space = spaces.make(space_name, env)
    trainer = make_train(env, space, PPOConfig(hidden=hidden))
    params = trainer.network.init(jax.random.PRNGKey(seed), jnp.zeros((1, env.observation_size)))
    rng = np.random.default_rng(seed)
    n = env.observation_size
    stats = RunningStats(count=jnp.asarray(1000.0), mean=jnp.asarray(rng.normal(size=n) * 0.1, jnp.float32),
                         m2=jnp.asarray(1000.0 * rng.uniform(0.5, 2.0, size=n), jnp.float32))
    # the exporter reads the run's config by attribute (`TrainConfig`): only the env's name
    config = types.SimpleNamespace(env=types.SimpleNamespace(name=env.config.name))
    return Run(config, env, space, trainer, None, params, stats, None)


def time_calls(policy, observations: np.ndarray, calls: int, warmup: int = 2000) -> np.ndarray:
    """Per-call wall time (µs) of `calls` single-observation calls."""
    n = len(observations)
    for i in range(warmup):
        policy(observations[i % n])
    out = np.empty(calls, np.int64)
    clock = time.perf_counter_ns
    gc.disable()
    try:
        for i in range(calls):
            obs = observations[i % n]
            t0 = clock()
            policy(obs)
            out[i] = clock() - t0
    finally:
        gc.enable()
    return out / 1e3


def stats_us(t: np.ndarray, prefix: str) -> dict:
    return {f"{prefix}_p50": float(np.percentile(t, 50)), f"{prefix}_p99": float(np.percentile(t, 99)),
            f"{prefix}_max": float(t.max())}


def bench_space(env, name: str, hidden: tuple[int, ...], observations: np.ndarray, calls: int, tmp: Path) -> dict:
    run = untrained_run(env, name, hidden)
    onnx_path = export_onnx(run, tmp / f"{name}.onnx")
    npz_path = export_numpy(run, tmp / f"{name}.npz")
    row = {"space": name, "ops": len(policy_program(run).ops)}
    row.update(stats_us(time_calls(OnnxPolicy(onnx_path), observations, calls), "onnx"))
    row.update(stats_us(time_calls(NumpyPolicy(npz_path), observations, calls), "numpy"))
    return row


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--spaces", nargs="+", default=list(spaces.SPACES), choices=list(spaces.SPACES))
    p.add_argument("--env", default="arm_reach_obstacles")
    p.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    p.add_argument("--calls", type=int, default=20_000)
    p.add_argument("--tag", default=None, help="results file tag (default: the machine)")
    args = p.parse_args(argv)

    env = envs.make(args.env, physics="mujoco")
    observations = np.asarray(scenes.scene_set(env, 256).obs, np.float32)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, name in enumerate(args.spaces):
            rows.append(bench_space(env, name, tuple(args.hidden), observations, args.calls, Path(tmp)))
            print_table([rows[-1]], header=i == 0)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} (1 min); goals: p99 <= {GOALS_US['onnx_p99']:g} µs onnx, "
          f"<= {GOALS_US['numpy_p99']:g} µs numpy")
    config = {**vars(args), "hidden": list(args.hidden), "goals_us": GOALS_US, "load_average_1min": load[0],
              "gc": "disabled while timing", "blas_threads": os.environ["OPENBLAS_NUM_THREADS"]}
    write_results("deploy_inference", rows, config, tag=args.tag)


if __name__ == "__main__":
    main()
