"""Environment steps/s per physics backend, against raw MuJoCo C batch stepping.

    python benchmarks/env_throughput.py                      # CPU default: mujoco backend
    python benchmarks/env_throughput.py --backends mujoco chain --envs 1024 4096
    python benchmarks/env_throughput.py --backends mjx chain --envs 4096 16384 65536   # a GPU

For each backend and env count: a jitted `lax.scan` of `--steps` control steps
of `vector_step` (the path the trainer uses: `vmap(env.step)` with compacted
auto-reset) under uniform random actions (drawn before timing, as the raw
row's are): physics, kinematics, reward, resets. The raw row steps
the same prepared model with `mujoco.batch.Batch` in a plain Python loop: the
physical limit for the CPU path. For the `mujoco` backend it steps the very
batch the environment's host call steps: two batches of the same model and
size step at speeds up to ~4 % apart, fixed for each batch's life (measured
on the 2-core CPU, identical states and controls), so a fresh batch would
make the ratio partly a draw of memory placement. The two are timed
alternately, `--repeats` times each; figures are medians, and `ratio_to_raw`
is the median of the per-pair ratios, so a load spike on the shared machine
hits both sides.
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from armjax import envs
from armjax.envs.base import vector_step
from benchmarks.common import print_table, write_results


def raw_batch_runner(env, num_envs: int, steps: int):
    """A callable that steps the same prepared model `steps` times, MuJoCo C only."""
    from mujoco import batch as mj_batch

    if env.physics.name == "mujoco":
        model, b = env.physics.model, env.physics.batch(num_envs)
    else:
        model = env.model
        b = mj_batch.Batch(model, nsim=num_envs, nthread=0)
    ctrl = b.bind("ctrl")
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    targets = rng.uniform(lo, hi, (steps, num_envs, model.nu))
    n_sub = env.physics.n_substeps

    def run():
        for t in range(steps):
            ctrl[:] = targets[t]
            b.step(nstep=n_sub)

    return run


def rollout_fn(env, num_envs: int):
    """`(states, actions (T, N, nu)) -> states`: the training path's env
    stepping, `vector_step` under `lax.scan`, to jit."""
    max_resets = max(1, num_envs // 16)

    def rollout(state, actions):
        def body(s, a):
            return vector_step(env, s, a, max_resets), None

        state, _ = jax.lax.scan(body, state, actions)
        return state

    return rollout


def env_runner(env, num_envs: int, steps: int):
    """(compiled rollout callable, compile seconds) for the training path
    (`rollout_fn`), random actions drawn before timing (as the raw row's
    are), so both sides time stepping alone."""
    rollout = rollout_fn(env, num_envs)
    # the same actions every repeat, as the raw row; the states differ anyway
    actions = jax.random.uniform(
        jax.random.PRNGKey(1), (steps, num_envs, env.action_size), minval=-1.0, maxval=1.0
    )
    state = env.reset_batch(jax.random.split(jax.random.PRNGKey(0), num_envs))
    t0 = time.perf_counter()
    compiled = jax.jit(rollout).lower(state, actions).compile()
    compile_s = time.perf_counter() - t0
    box = {"state": state}

    def run():
        box["state"] = jax.block_until_ready(compiled(box["state"], actions))

    run()  # warm-up
    return run, compile_s


def elapsed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="arm_reach", choices=envs.names())
    p.add_argument("--backends", nargs="+", default=["mujoco"], choices=["mujoco", "mjx", "chain"])
    p.add_argument("--envs", nargs="+", type=int, default=[256, 1024, 4096])
    p.add_argument("--steps", type=int, default=100, help="control steps per timed rollout")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--tag", default=None, help="suffix of the results file (default: machine)")
    args = p.parse_args()

    rows = []
    for backend in args.backends:
        env = envs.make(args.env, physics=backend)
        for n in args.envs:
            raw = raw_batch_runner(env, n, args.steps)
            run, compile_s = env_runner(env, n, args.steps)
            # interleaved, so both see the same machine load; ratios per pair
            t_raw, t_env = [], []
            for _ in range(args.repeats):
                t_raw.append(elapsed(raw))
                t_env.append(elapsed(run))
            work = n * args.steps
            rows.append(
                {
                    "backend": backend,
                    "num_envs": n,
                    "env_steps_per_s": work / statistics.median(t_env),
                    "raw_batch_steps_per_s": work / statistics.median(t_raw),
                    "ratio_to_raw": statistics.median(r / e for r, e in zip(t_raw, t_env)),
                    "compile_s": compile_s,
                }
            )
            print_table(rows[-1:], header=len(rows) == 1)
    write_results("env_throughput", rows, vars(args), tag=args.tag)


if __name__ == "__main__":
    main()
