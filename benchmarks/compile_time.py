"""Where the compile time of a training start goes: each program alone, and
the env step's parts.

    python benchmarks/compile_time.py                       # arm_reach, physics=chain
    python benchmarks/compile_time.py --repeats 3 -- physics=chain env.self_collision.guard=null

Two tables, every XLA compile timed alone, one after another in one process
(`train.py` compiles its programs two at a time, so their sum, not their
maximum, is what its start waits for on a 2-core CPU):

* **programs**: the three a `train.py` start compiles: `init` (network init
  and the first resets), `evaluate` (the final evaluation) and `iterate`
  (rollout and PPO update), from the composed config of the overrides after
  `--`; tracing and lowering (Python, paid on every start) apart from XLA's
  compile (what the persistent cache saves).
* **env step**: `benchmarks/env_throughput.py`'s rollout (`vector_step` under
  `lax.scan`) of the task as configured, then with the self-collision guard
  off, with self-collision off too, and the physics step alone (vmapped), so
  that each part's share is a difference of two rows.

No persistent cache is used: every compile is a cold one. The figures are
medians over `--repeats` runs of each compile.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp

from armjax.config import build, compose
from armjax.runner import lowerings, schedule, trace_init, trace_store
from benchmarks.common import print_table, write_results
from benchmarks.env_throughput import rollout_fn

ENVS = 1024


def timed(lower: Callable[[], Any], repeats: int) -> dict[str, float]:
    """Median seconds of `lower()` (trace and lower) and of XLA's compile."""
    trace, xla = [], []
    for _ in range(repeats):
        jax.clear_caches()  # else a repeat reuses the traces and the executable
        t0 = time.perf_counter()
        lowered = lower()
        t1 = time.perf_counter()
        lowered.compile()
        trace.append(t1 - t0)
        xla.append(time.perf_counter() - t1)
    return {"trace_lower_s": statistics.median(trace), "compile_s": statistics.median(xla)}


def program_rows(overrides: list[str], repeats: int) -> list[dict]:
    cfg = compose(overrides)
    cfg = dataclasses.replace(cfg, eval_episodes=cfg.eval_episodes or 1000)  # 0 would skip the evaluation's compile
    env, space, trainer = build(cfg)
    key = jax.random.PRNGKey(0)
    chunk = schedule(cfg)[0]
    store = trace_store(cfg, chunk, env, space, folder=None)  # traced as train.py traces them, nothing kept
    shapes = trace_init(trainer, key, store)[1]
    programs = {"init": lambda: trace_init(trainer, key, store)[0](),
                **lowerings(env, trainer, cfg, shapes, chunk, store)}
    return [{"table": "programs", "part": name, **timed(lower, repeats)} for name, lower in programs.items()]


def step_rows(overrides: list[str], repeats: int) -> list[dict]:
    variants = {
        "env step (vector_step, lax.scan)": [],
        "  self-collision guard off": ["env.self_collision.guard=null"],
        "  and self-collision off": ["env.self_collision.guard=null", "env.self_collision.enabled=false"],
    }
    rows = []
    for name, extra in variants.items():
        env, _, _ = build(compose(overrides + extra))
        state = env.reset_batch(jax.random.split(jax.random.PRNGKey(0), ENVS))
        actions = jnp.zeros((4, ENVS, env.action_size))
        rollout = jax.jit(rollout_fn(env, ENVS))
        rows.append({"table": "env step", "part": name, **timed(lambda: rollout.lower(state, actions), repeats)})
    # the physics is the same in every variant: the last one's
    p = state.physics
    step = jax.vmap(lambda q, v, u: env.physics.step(q, v, u))
    rows.append({"table": "env step", "part": f"physics step alone ({env.physics.name})",
                 **timed(lambda: jax.jit(step).lower(p.qpos, p.qvel, p.ctrl), repeats)})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--tag", default=None, help="suffix of the results file (default: machine)")
    p.add_argument("overrides", nargs="*", help="train.py overrides (after --); default env=arm_reach")
    args = p.parse_args()
    overrides = args.overrides or ["env=arm_reach"]
    if not any(o.startswith("env=") for o in overrides):
        overrides = ["env=arm_reach"] + overrides
    rows = program_rows(overrides, args.repeats)
    print_table(rows)
    print(f"sum of XLA compiles: {sum(r['compile_s'] for r in rows):.1f} s")
    steps = step_rows(overrides, args.repeats)
    print_table(steps)
    write_results("compile_time", rows + steps, {**vars(args), "overrides": overrides, "num_envs": ENVS},
                  tag=args.tag)


if __name__ == "__main__":
    main()
