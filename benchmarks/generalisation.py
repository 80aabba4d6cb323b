"""Generalisation: every trained policy on every held-out set it can play.

    python benchmarks/generalisation.py --run arm_reach=runs/a --run arm_reach_obstacles=runs/b \\
        --run arm_reach_workspace=runs/c [--episodes 1000]

A held-out set is 1000 episodes drawn (from a seed training never uses,
`armjax.scenes`) from one task preset's distribution of starts, targets and
obstacles, played in that preset's success mode and time limit. A policy
plays a set through its own environment (observation layout, dynamics) with
the set's distribution: policies without obstacle inputs play only the sets
without obstacles, and the obstacle policies only the sets with them.
Columns: success in the set's own mode, the touch outcome (ever within the
radius), collisions split into table / self / obstacle, final distance and
the median step of the first entry. Rows go to
`benchmarks/results/generalisation-<machine>.json`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.common import print_table, write_results

# what defines a set: the scene distribution, the success rule and the time limit
DISTRIBUTION = ("start_region", "target_region", "workspace_scale", "target_range", "init_noise",
                "obstacles.min_count", "obstacles.max_count", "success.mode", "episode_length", "sample_candidates")
SETS = ("arm_reach", "arm_reach_workspace", "arm_reach_obstacles", "arm_reach_obstacles_workspace")


def cell(run, policy: str, heldout: str, episodes: int) -> dict | None:
    from armjax import envs, scenes

    preset = envs.make_config(heldout)
    if preset.obstacles.enabled != run.env.has_obstacles:
        return None  # the policy's observation has no room for (or needs) obstacles
    overrides: dict = {}
    for path in DISTRIBUTION:  # "success.mode": the success group's mode
        *groups, leaf = path.split(".")
        node, value = overrides, preset
        for group in groups:
            node, value = node.setdefault(group, {}), getattr(value, group)
        node[leaf] = getattr(value, leaf)
    env = scenes.env_like(run, **overrides)
    r = scenes.evaluate_run(run, episodes, env=env)
    return {"policy": policy, "heldout": heldout, "success": r["success_rate"], "reach": r.get("reach_rate"),
            "collision": r["collision_rate"], "table": r.get("collision_table_rate"),
            "self": r.get("collision_self_rate"), "obstacle": r.get("collision_obstacle_rate"),
            "final_distance_m": r["final_distance_mean"], "reach_step_p50": r.get("reach_step_p50"),
            "reach_speed_p50": r.get("reach_speed_p50"), "episodes": r["episodes"]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", action="append", required=True, metavar="NAME=RUN_DIR")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--sets", nargs="+", default=list(SETS), choices=SETS)
    p.add_argument("--tag", default=None, help="suffix of the results file (default: machine)")
    args = p.parse_args()
    from armjax.artifacts import load_run

    rows = []
    for item in args.run:
        name, _, path = item.partition("=")
        run = load_run(Path(path))
        for heldout in args.sets:
            row = cell(run, name, heldout, args.episodes)
            if row is not None:
                rows.append({**row, "run": path})
                print_table(rows[-1:], header=len(rows) == 1)
    write_results("generalisation", rows, vars(args), tag=args.tag)


if __name__ == "__main__":
    main()
