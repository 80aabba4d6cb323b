"""End-to-end PPO training env steps/s (rollout + update), against the physics alone.

    python benchmarks/train_throughput.py                          # CPU: mujoco backend
    python benchmarks/train_throughput.py --backends chain mjx --envs 16384 65536 --no-raw

For each backend and env count, a compiled chunk of `--iterations` PPO
iterations (the task's shipped PPO settings, env count overridden) is timed
after compilation. In the same run, alternating with it:

* `raw`: `mujoco.batch.Batch` stepping of the same model from a Python loop,
  the ceiling of the CPU path (`ratio_to_raw`);
* `bare`: a jitted random-action rollout of the same environment through the
  same backend (`ratio_to_bare`): what the PPO update and policy cost on top.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import jax

from armjax import envs, spaces
from armjax.compile_cache import enable_compile_cache
from armjax.config import compose
from armjax.ppo import PPOConfig, make_train
from benchmarks.common import print_table, write_results
from benchmarks.env_throughput import elapsed, env_runner, raw_batch_runner


def shipped(task: str) -> PPOConfig:
    """The PPO settings `python train.py env=<task>` trains with."""
    return compose([f"env={task}"]).ppo


def trainer_runner(env, ppo: PPOConfig, num_envs: int, iterations: int, minibatches: int | None):
    cfg = dataclasses.replace(ppo, num_envs=num_envs, total_env_steps=10**12,
                              num_minibatches=minibatches or ppo.num_minibatches)
    tr = make_train(env, spaces.make("continuous", env), cfg)
    state = jax.jit(tr.init)(jax.random.PRNGKey(0))
    t0 = time.perf_counter()
    compiled = jax.jit(tr.iterate, static_argnums=1).lower(state, iterations).compile()
    compile_s = time.perf_counter() - t0
    box = {"state": state}

    def run():
        box["state"], m = compiled(box["state"])
        jax.block_until_ready(m)

    run()  # warm-up
    return run, compile_s, iterations * cfg.steps_per_iteration


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="arm_reach", choices=envs.names())
    p.add_argument("--backends", nargs="+", default=["mujoco"], choices=["mujoco", "mjx", "chain"])
    p.add_argument("--envs", nargs="+", type=int, default=[1024, 4096])
    p.add_argument("--iterations", type=int, default=5, help="PPO iterations per timed call")
    p.add_argument("--minibatches", type=int, default=None, help="default: the task's")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--no-raw", action="store_true", help="skip the MuJoCo C ceiling (e.g. on a GPU host)")
    p.add_argument("--compile-cache", default=None)
    p.add_argument("--tag", default=None)
    args = p.parse_args()
    enable_compile_cache(args.compile_cache)

    ppo = shipped(args.env)
    rows = []
    for backend in args.backends:
        env = envs.make(args.env, physics=backend)
        for n in args.envs:
            train, compile_s, work = trainer_runner(env, ppo, n, args.iterations, args.minibatches)
            steps = work // n  # control steps per timed call, for the bare and raw rows
            bare, _ = env_runner(env, n, steps)
            raw = None if args.no_raw else raw_batch_runner(env, n, steps)
            t_train, t_bare, t_raw = [], [], []
            for _ in range(args.repeats):
                t_train.append(elapsed(train))
                t_bare.append(elapsed(bare))
                if raw is not None:
                    t_raw.append(elapsed(raw))
            row = {
                "backend": backend,
                "num_envs": n,
                "train_steps_per_s": work / statistics.median(t_train),
                "bare_rollout_steps_per_s": work / statistics.median(t_bare),
                "ratio_to_bare": statistics.median(b / t for b, t in zip(t_bare, t_train)),
                "compile_s": compile_s,
            }
            if raw is not None:
                row["raw_batch_steps_per_s"] = work / statistics.median(t_raw)
                row["ratio_to_raw"] = statistics.median(r / t for r, t in zip(t_raw, t_train))
            rows.append(row)
            print_table([row], header=len(rows) == 1)
    write_results("train_throughput", rows, {**vars(args), "ppo": dataclasses.asdict(ppo)}, tag=args.tag)


if __name__ == "__main__":
    main()
