"""The planner on the held-out obstacle scenes: RRT* + B-spline paths, played in the env.

    python benchmarks/planner.py                    # the first 200 held-out scenes
    python benchmarks/planner.py --episodes 1000 --margin 0.02

Each scene (`armjax.scenes`, the set the policies are evaluated on) gets a
joint-space plan from the commanded start to the goal configuration its
target was drawn from (`armjax.planning`); the env then plays the path's
joint-target increments at half the joints' velocity limits, with the same
success and collision rules as the policy's evaluation. Scenes where no plan
is found hold still (a time-out). Prints and writes success, collisions,
plans found and planning time (median, p95) per scene.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import print_table, write_results  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--margin", type=float, default=None, help="planner clearance (m); default PlannerConfig's")
    p.add_argument("--speed", type=float, default=0.5, help="fraction of the velocity limits the path is played at")
    p.add_argument("--tag", default=None)
    args = p.parse_args(argv)

    from tqdm.auto import tqdm

    from armjax import envs, planning, scenes

    env = envs.make("arm_reach_obstacles", physics="mujoco")
    config = planning.PlannerConfig() if args.margin is None else planning.PlannerConfig(margin=args.margin)
    held = scenes.scene_set(env, args.episodes)
    horizon = env.episode_length
    actions = np.zeros((args.episodes, horizon, env.action_size), np.float32)
    plans = []
    for i in tqdm(range(args.episodes), desc="plan", unit="scene"):
        state = jax.tree.map(lambda x: x[i], held)
        plan = planning.plan_path(env, state, config)
        plans.append(plan)
        if plan.found:
            a = planning.follow(env, state, plan.path, args.speed)[:horizon]
            actions[i, : len(a)] = a
    table = jnp.asarray(actions)

    def act(states, _key):
        step = jnp.minimum(states.info["step"], horizon - 1)
        return table[jnp.arange(args.episodes), step]

    out = jax.jit(lambda s, k: scenes.play(env, act, s, k))(held, jax.random.PRNGKey(0))
    result = scenes.summarize(out, held)
    seconds = np.asarray([pl.seconds for pl in plans])
    found = np.asarray([pl.found for pl in plans])
    steps = np.asarray([np.count_nonzero(np.abs(actions[i]).sum(1)) for i in range(args.episodes)])
    row = {
        "episodes": args.episodes,
        "plans_found": float(found.mean()),
        "success": result["success_rate"],
        "collision": result["collision_rate"],
        "timeouts": result["failures"]["timeouts"],
        "plan_s_median": float(np.median(seconds)),
        "plan_s_p95": float(np.percentile(seconds, 95)),
        "path_steps_median": float(np.median(steps[found])) if found.any() else None,
        "smoothed": float(np.mean([pl.smoothed for pl in plans if pl.found])) if found.any() else None,
    }
    print_table([row])
    write_results("planner", [row], {**vars(args), "planner": dataclasses.asdict(config)},
                  tag=args.tag, scenes=result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
