"""Batched IK on the held-out obstacle-scene targets: compile time, time per target, success.

    python benchmarks/ik.py                          # 1000 held-out targets, IKConfig's defaults
    python benchmarks/ik.py --targets 200 --restarts 32

Each held-out scene (`armjax.scenes`) has a Cartesian target and obstacles;
`armjax.planning.solve_ik` gets all of them in one batched call, seeded at the
scene's start. The first call is timed with its compile; the per-target
time is the median of `--repeats` further calls (new keys, same shapes)
divided by the batch size. Prints and writes the outcomes (over every
key's call), the position error of the goals returned (p50, p95, max) and
how far the nearest goal lies from the start next to the scene's own goal
configuration.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from armjax.planning import IKOutcome  # noqa: E402
from benchmarks.common import cpu_model, print_table, write_results  # noqa: E402


def _timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args, **kwargs))
    return out, time.perf_counter() - t0


def _row(results: list, held, seconds: list[float], first_s: float) -> dict:
    """The figures of the batched results (one per key) over the held-out scenes:
    outcomes over every key, errors and distances of the last."""
    outcome = np.stack([np.asarray(r.outcome) for r in results])
    r = jax.device_get(results[-1])
    n = len(r.outcome)
    err = r.error[r.valid]  # every goal returned, not only the first
    start, own_goal = np.asarray(held.physics.ctrl), np.asarray(held.info["goal_qpos"])
    ok = r.reachable
    return {
        "targets": n,
        "keys": len(results),
        "success": float((outcome == IKOutcome.REACHED).mean()),
        "success_worst_key": float((outcome == IKOutcome.REACHED).mean(1).min()),
        "out_of_reach": int((outcome == IKOutcome.OUT_OF_REACH).sum()),
        "colliding_only": int((outcome == IKOutcome.COLLIDING).sum()),
        "first_call_s": first_s,
        "compile_s": first_s - float(np.median(seconds)),  # the first call less one run
        "batch_s": float(np.median(seconds)),
        "per_target_ms": float(np.median(seconds)) / n * 1e3,
        "error_mm_p50": float(np.percentile(err, 50)) * 1e3 if len(err) else None,
        "error_mm_p95": float(np.percentile(err, 95)) * 1e3 if len(err) else None,
        "error_mm_max": float(err.max()) * 1e3 if len(err) else None,
        "goals_per_target": float(r.valid.sum(1).mean()),
        # rad from the start: the nearest IK goal against the one the scene was drawn from
        "nearest_goal_rad_median": float(np.median(np.linalg.norm(r.goal[ok] - start[ok], axis=1))),
        "scene_goal_rad_median": float(np.median(np.linalg.norm(own_goal - start, axis=1))),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--targets", type=int, default=1000)
    p.add_argument("--restarts", type=int, default=None, help="default IKConfig's")
    p.add_argument("--iterations", type=int, default=None, help="default IKConfig's")
    p.add_argument("--repeats", type=int, default=3, help="timed calls after the compile")
    p.add_argument("--tag", default=None)
    args = p.parse_args(argv)

    from armjax import envs, planning, scenes

    env = envs.make("arm_reach_obstacles", physics="mujoco")
    overrides = {k: getattr(args, k) for k in ("restarts", "iterations") if getattr(args, k) is not None}
    config = planning.IKConfig(**overrides)
    held = jax.block_until_ready(scenes.scene_set(env, args.targets))
    problem = (held.info["target"], held.info["obstacles"], held.physics.ctrl)
    result, first_s = _timed(planning.solve_ik, env, *problem, config=config, key=jax.random.PRNGKey(0))
    results, seconds = [result], []
    for i in range(1, args.repeats + 1):
        result, s = _timed(planning.solve_ik, env, *problem, config=config, key=jax.random.PRNGKey(i))
        results.append(result)
        seconds.append(s)
    row = _row(results, held, seconds, first_s)
    print(f"{cpu_model()} ({jax.default_backend()}, {jax.devices()[0].device_kind})")
    print_table([row])
    write_results("ik", [row], {**vars(args), "ik": dataclasses.asdict(config)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
