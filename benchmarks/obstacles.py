"""A shipped command, `python train.py env=<task>`, timed whole, then its held-out scenes.

    python benchmarks/obstacles.py                        # env=arm_reach_obstacles, seed 0, this machine
    python benchmarks/obstacles.py --seeds 5 6 7
    python benchmarks/obstacles.py --env arm_reach --seeds 0 1 2
    python benchmarks/obstacles.py --seeds 0 -- ppo.total_env_steps=2e5   # extra overrides (a smoke run)

Each seed runs the shipped command in a fresh process (as a user would: Python
start-up, imports, Hydra, the compiles, training, checkpoints and the run's own
final evaluation all count; `compile_cache=null`, so no earlier run's
compiles help), and its wall-clock time is taken from outside. With
`--compile-cache DIR` the runs share a persistent compile cache there, as a
user's runs share the default one: each seed after the first is a second
start, its programs loaded from the cache. The trained
policy then plays the fixed held-out scene set (`armjax.scenes`, 1000 scenes
drawn from a seed training never uses; with 1-3 obstacles for the obstacle
tasks) deterministically. Goals: success ≥ 98 % (arm_reach_obstacles_workspace
95 %), collisions ≤ 1 %, whole command (arm_reach_obstacles) ≤ 15 min on a CPU
and ≤ 2 min on one GPU, (arm_reach) ≤ 1 min on a CPU, (the workspace tasks)
≤ 60 min on a CPU and ≤ 10 min on one GPU. The printed table and the JSON (named
`obstacles-*` for arm_reach_obstacles, else `<task>-*`) give each seed's
figures and the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import jax

from benchmarks.common import print_table, run_timed, seed_summary, write_results

ROOT = Path(__file__).resolve().parent.parent
GOALS = {"success": 0.98, "collision": 0.01, "wall_s": {"cpu": 900.0, "gpu": 120.0}}
# the tasks whose goals differ from GOALS'
SUCCESS_GOALS = {"arm_reach_obstacles_workspace": 0.95}
WALL_GOALS = {"arm_reach": {"cpu": 60.0, "gpu": 60.0},
              "arm_reach_workspace": {"cpu": 3600.0, "gpu": 600.0},
              "arm_reach_obstacles_workspace": {"cpu": 3600.0, "gpu": 600.0}}
# held-out figures copied into each row besides success and collisions
HELDOUT_KEYS = ("collision_table_rate", "collision_self_rate", "collision_obstacle_rate", "reach_rate",
                "reach_speed_p50", "reach_speed_p95", "overshoot_p95", "final_distance_mean")


def run_seed(env: str, seed: int, runs_dir: Path, overrides: list[str], timeout: float,
             cache: Path | None = None) -> dict:
    name = f"{env}-seed{seed}"
    cmd = [sys.executable, "train.py", f"env={env}", f"seed={seed}", f"runs_dir={runs_dir}",
           f"run_name={name}", "progress=false", f"compile_cache={cache or 'null'}", *overrides]
    wall, _ = run_timed(cmd, timeout, ROOT)
    run_dir = runs_dir / name
    summary = json.loads((run_dir / "summary.json").read_text())
    # a process of its own too: this one keeps off the accelerator, whose
    # memory the training processes need
    ev = subprocess.run([sys.executable, "-m", "armjax", "scenes", str(run_dir), "--episodes", "1000"],
                        cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=True)
    heldout = json.loads(ev.stdout)
    failures = heldout.get("failures", {})
    return {
        "seed": seed,
        "compile_cache": cache is not None,
        "success": heldout["success_rate"],
        "collision": heldout["collision_rate"],
        "timeouts": failures.get("timeouts"),
        "wall_s": round(wall, 1),
        **{k: summary[k] for k in ("setup_s", "compile_s", "train_s", "checkpoint_s", "eval_s",
                                   "env_steps", "num_envs", "physics")},
        "min_clearance_p5_m": heldout.get("min_clearance_percentiles_m", {}).get("5"),
        **{k: heldout[k] for k in HELDOUT_KEYS if k in heldout},
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="arm_reach_obstacles", help="the task of `python train.py env=<task>`")
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--runs-dir", type=Path, default=None, help="where the runs go (default: a temporary folder)")
    p.add_argument("--timeout", type=float, default=3600.0, help="seconds per training command")
    p.add_argument("--tag", default=None, help="suffix of the results file (default: machine)")
    p.add_argument("--compile-cache", type=Path, default=None,
                   help="a persistent compile cache the runs share (default: none, every run compiles)")
    p.add_argument("overrides", nargs="*", help="extra train.py overrides, after `--`")
    args = p.parse_args()

    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        runs_dir = (args.runs_dir or Path(tmp)).resolve()
        cache = args.compile_cache and args.compile_cache.resolve()
        rows = []
        for seed in args.seeds:
            rows.append(run_seed(args.env, seed, runs_dir, args.overrides, args.timeout, cache))
            print_table(rows[-1:], header=len(rows) == 1)
    kind = "cpu" if jax.default_backend() == "cpu" else "gpu"  # only now: see run_seed
    goal_wall = WALL_GOALS.get(args.env, GOALS["wall_s"])[kind]
    goals = {**GOALS, "success": SUCCESS_GOALS.get(args.env, GOALS["success"]), "wall_s": goal_wall}
    med, met = seed_summary(rows, goals, "whole command")
    name = "obstacles" if args.env == "arm_reach_obstacles" else args.env
    write_results(name, rows, vars(args), tag=args.tag, median=med, goals=goals, seeds_meeting=met,
                  load_average={"before": list(load_before), "after": list(os.getloadavg())})


if __name__ == "__main__":
    main()
