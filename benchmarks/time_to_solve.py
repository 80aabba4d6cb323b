"""Wall-clock and env steps until deterministic success ≥ 98% on arm_reach.

    python benchmarks/time_to_solve.py                                 # CPU, shipped defaults, 3 seeds
    python benchmarks/time_to_solve.py --physics mjx --num-envs 16384 --cold-warm

Each seed trains with the shipped PPO settings in chunks of `--chunk`
iterations. Whenever the training (stochastic) success rate of the last
iteration passes `--trigger`, the mode policy is evaluated on `--episodes`
fresh episodes; the run is solved at the first evaluation with success ≥
`--target`. Time to solve = compilation + training wall-clock up to that
chunk; the evaluations' own time is reported apart (`eval_s`). Figures are
medians over seeds.

`--cold-warm` runs every seed twice, each in a fresh process: first with an
empty persistent compilation cache (cold), then with the cache that run left
(warm), as a user running the same command twice would see.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time

import jax

from armjax import envs, spaces
from armjax.compile_cache import enable_compile_cache
from armjax.evaluate import make_actor, rollout_episodes, summarize
from armjax.ppo import PPOConfig, make_train
from benchmarks.common import print_table, write_results


def solve(env, cfg: PPOConfig, seed: int, chunk: int, trigger: float, target: float, episodes: int,
          max_steps: float) -> dict:
    space = spaces.make("continuous", env)
    tr = make_train(env, space, cfg)
    t_start = time.perf_counter()
    state = jax.jit(tr.init)(jax.random.PRNGKey(seed))
    iterate = jax.jit(tr.iterate, static_argnums=1).lower(state, chunk).compile()
    jax.block_until_ready(state)
    compile_s = time.perf_counter() - t_start

    def evaluate(params, obs_stats, key):
        act = make_actor(tr, params, obs_stats, deterministic=True)
        return rollout_episodes(env, act, key, episodes)[0]

    eval_fn = jax.jit(evaluate)
    train_s, eval_s, curve = 0.0, 0.0, []
    solved = None
    while float(state.env_steps) < max_steps:
        t = time.perf_counter()
        state, m = iterate(state)
        success = float(m["success_rate"][-1])
        train_s += time.perf_counter() - t
        point = {"wall_s": compile_s + train_s, "env_steps": float(state.env_steps), "train_success": success}
        if success >= trigger:
            t = time.perf_counter()
            det = summarize(eval_fn(state.params, state.obs_stats, jax.random.PRNGKey(10_000 + seed)))
            eval_s += time.perf_counter() - t
            point["eval_success"] = det["success_rate"]
            if det["success_rate"] >= target:
                solved = point
        curve.append(point)
        if solved:
            break
    return {
        "seed": seed,
        "solved": solved is not None,
        "time_to_solve_s": solved["wall_s"] if solved else None,
        "env_steps_to_solve": solved["env_steps"] if solved else None,
        "eval_success": solved["eval_success"] if solved else None,
        "compile_s": compile_s,
        "train_s": train_s,
        "eval_s": eval_s,
        "curve": curve,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--physics", default="auto", choices=["auto", "mujoco", "mjx", "chain"])
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--minibatches", type=int, default=8)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--chunk", type=int, default=5)
    p.add_argument("--trigger", type=float, default=0.97)
    p.add_argument("--target", type=float, default=0.98)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--max-steps", type=float, default=2e7)
    p.add_argument("--compile-cache", default=None)
    p.add_argument("--cold-warm", action="store_true", help="each seed cold, then warm, in fresh processes")
    p.add_argument("--json-out", default=None, help=argparse.SUPPRESS)  # child process of --cold-warm
    p.add_argument("--tag", default=None)
    args = p.parse_args()

    if args.cold_warm:
        runs = []
        for seed in args.seeds:
            cache = tempfile.mkdtemp(prefix="armjax-jaxcache-")
            for cache_state in ("cold", "warm"):
                out = tempfile.mktemp(suffix=".json")
                child = [a for a in sys.argv[1:] if a != "--cold-warm"]
                child = _drop_option(child, "--seeds") + ["--seeds", str(seed), "--compile-cache", cache,
                                                         "--json-out", out]
                subprocess.run([sys.executable, __file__, *child], check=True)
                for r in json.loads(open(out).read()):
                    runs.append({"cache": cache_state, **r})
    else:
        enable_compile_cache(args.compile_cache)
        env = envs.make("arm_reach", physics=args.physics)
        cfg = PPOConfig(num_envs=args.num_envs, rollout_length=16, num_epochs=4, num_minibatches=args.minibatches,
                        learning_rate=1e-3, hidden=(64, 64), total_env_steps=int(args.max_steps))
        runs = [{"physics": env.physics.name, **solve(env, cfg, s, args.chunk, args.trigger, args.target,
                                                      args.episodes, args.max_steps)}
                for s in args.seeds]
        if args.json_out:
            with open(args.json_out, "w") as f:
                json.dump(runs, f)
            return
    for r in runs:
        print_table([{k: v for k, v in r.items() if k != "curve"}], header=r is runs[0])
    summaries = []
    for cache_state in sorted({r.get("cache", "-") for r in runs}):
        group = [r for r in runs if r.get("cache", "-") == cache_state]
        solved = [r for r in group if r["solved"]]
        summaries.append({
            "cache": cache_state,
            "physics": group[0]["physics"],
            "num_envs": args.num_envs,
            "seeds_solved": f"{len(solved)}/{len(group)}",
            "median_time_to_solve_s": statistics.median(r["time_to_solve_s"] for r in solved) if solved else None,
            "median_env_steps_to_solve": statistics.median(r["env_steps_to_solve"] for r in solved) if solved else None,
            "median_compile_s": statistics.median(r["compile_s"] for r in group),
        })
    print_table(summaries)
    write_results("time_to_solve", runs, vars(args), tag=args.tag or None, summary=summaries)


def _drop_option(argv: list[str], name: str) -> list[str]:
    """argv without `name` and the values that follow it."""
    out, skipping = [], False
    for a in argv:
        if a == name:
            skipping = True
        elif skipping and a.startswith("--"):
            skipping = False
            out.append(a)
        elif not skipping:
            out.append(a)
    return out


if __name__ == "__main__":
    main()
