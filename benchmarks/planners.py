"""OMPL's planners side by side on the held-out obstacle scenes.

    python benchmarks/planners.py                          # 200 scenes: RRTConnect, RRTstar, BITstar
    python benchmarks/planners.py --episodes 1000 --planners RRTConnect,InformedRRTstar --no-play

Every scene (`armjax.scenes`, the set the policies are evaluated on) is
planned by each planner in turn, from the commanded start to the goal
configuration its target was drawn from, so that the machine's load falls on
all of them alike (`armjax.planning.plan_path`, `--time-limit` each). Each gets: plans found, planning time p50/p95
over every scene (a failed plan counts its whole budget), joint-space length
of the smoothed path (median over the scenes it solved, and over the scenes
every planner solved), and what its validity callbacks cost
(per-state callbacks per second, and configurations per second with the
batched motion checks), next to a per-state callback of NumPy alone and
one jitted call of 1 and of 64 configurations (`callbacks` in the JSON). With --play (the default) the paths are also played
in the env (`planning.follow`: joint-target increments at half the velocity
limits, same success and collision rules as the policies' evaluation), and
the first planner's path once more as its TOPP-RA trajectory (`--timing` row).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import cpu_model, print_table, write_results  # noqa: E402

def _planner(env, name: str, time_limit: float) -> Callable:
    """state → (Plan, Checks or None) for one planner name."""
    from armjax.planning import planners

    config = planners.OMPLConfig(planner=name, time_limit=time_limit)

    def plan(state):
        checks = planners.Checks()
        return planners.plan_path(env, state, config, checks=checks), checks

    return plan


def _plan_all(env, held, names: list[str], time_limit: float, episodes: int) -> dict[str, dict]:
    """Each planner on each scene, in turn per scene: its plans and summed checks."""
    from tqdm.auto import tqdm

    from armjax.planning import planners

    plan_fns = {n: _planner(env, n, time_limit) for n in names}
    first = jax.tree.map(lambda x: x[0], held)
    for fn in plan_fns.values():  # compile every checker size before the clock matters
        fn(first)
    out = {n: {"plans": [], "checks": planners.Checks()} for n in names}
    for i in tqdm(range(episodes), desc="plan", unit="scene"):
        state = jax.tree.map(lambda x: x[i], held)
        for n, fn in plan_fns.items():
            plan, checks = fn(state)
            out[n]["plans"].append(plan)
            out[n]["checks"].add(checks)
    return out


def _length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def _row(name: str, result: dict, common: np.ndarray) -> dict:
    plans = result["plans"]
    found = np.asarray([p.found for p in plans])
    ms = np.asarray([p.seconds for p in plans]) * 1e3
    lengths = np.asarray([_length(p.path) if p.found else np.nan for p in plans])
    checks = result["checks"]
    return {
        "planner": name,
        "plans_found": float(found.mean()),
        "plan_ms_p50": float(np.median(ms)),
        "plan_ms_p95": float(np.percentile(ms, 95)),
        "length_median": float(np.nanmedian(lengths)) if found.any() else None,
        "length_common_median": float(np.median(lengths[common])) if common.any() else None,
        "smoothed": float(np.mean([p.smoothed for p in plans if p.found])) if found.any() else None,
        "state_checks_per_s": checks.states_per_second,
        "configurations_per_s": checks.configurations_per_second,
        "callback_share": (checks.state_seconds + checks.motion_seconds) / (ms.sum() / 1e3),
    }


def _play(env, held, actions: np.ndarray) -> dict:
    """Success and collision rates with the given (episodes, horizon, nu) actions."""
    from armjax import scenes

    table = jnp.asarray(actions)
    n, horizon = actions.shape[:2]

    def act(states, _key):
        return table[jnp.arange(n), jnp.minimum(states.info["step"], horizon - 1)]

    out = jax.jit(lambda s, k: scenes.play(env, act, s, k))(held, jax.random.PRNGKey(0))
    summary = scenes.summarize(out, held)
    return {"success": summary["success_rate"], "collision": summary["collision_rate"],
            "timeouts": summary["failures"]["timeouts"]}


def _actions(env, held, plans: list, speed: float, timing=None) -> np.ndarray:
    """Per scene: the path followed at `speed` (planning.follow), or (with a TimingConfig) the
    targets of the TOPP-RA trajectory along its spline; zeros (hold still) where there
    is no plan."""
    from armjax.planning import CheckConfig, Checker, follow, trajectory

    horizon = env.episode_length
    actions = np.zeros((len(plans), horizon, env.action_size), np.float32)
    for i, plan in enumerate(plans):
        if not plan.found:
            continue
        state = jax.tree.map(lambda x: x[i], held)
        if timing is not None:  # the same spline again from the waypoints (smoothing is deterministic)
            checker = Checker(env, state.info["obstacles"], CheckConfig())
            smoothed = trajectory.smooth(checker, plan.waypoints)
            a = trajectory.to_actions(env, trajectory.timed(env, smoothed, timing))
        else:
            a = follow(env, state, plan.path, speed)
        actions[i, : min(horizon, len(a))] = a[:horizon]
    return actions


class _Ball:
    """A checker of NumPy alone (a ball of configurations blocked): what OMPL's
    callbacks cost without the jitted check."""

    def __init__(self, config, chunk: int):
        self.config, self.chunk = config, chunk

    def free(self, q):
        return np.linalg.norm(np.asarray(q) - 1.0, axis=1) > 0.5

    def warm(self, nq):
        pass


def _callback_costs(env, held) -> dict:
    """Per-state callback rates inside BIT* (which checks a state per sample): with a
    trivial NumPy check and with the env's jitted one; and one jitted call of 1 and
    of 64 configurations."""
    import time

    from armjax.planning import CheckConfig, Checker, planners

    config = planners.OMPLConfig(planner="BITstar", time_limit=2.0)
    lo, hi = np.asarray(env.joint_low, np.float64), np.asarray(env.joint_high, np.float64)
    trivial, jitted = planners.Checks(), planners.Checks()
    for seed in range(1, 6):
        c = dataclasses.replace(config, seed=seed)
        planners.solve(_Ball(CheckConfig(), 64), np.zeros(6), np.full((1, 6), 2.0), lo, hi, c, trivial)
        planners.plan_path(env, jax.tree.map(lambda x: x[seed], held), c, checks=jitted)
    checker = Checker(env, jax.tree.map(lambda x: x[0], held).info["obstacles"])
    call_us = {}
    for n in (1, 64):
        q = np.zeros((n, 6))
        checker.free(q)
        t0 = time.perf_counter()
        for _ in range(500):
            checker.free(q)
        call_us[n] = (time.perf_counter() - t0) / 500 * 1e6
    return {"numpy_state_checks_per_s": trivial.states_per_second, "jitted_state_checks_per_s": jitted.states_per_second,
            "jitted_call_us_1": call_us[1], "jitted_call_us_64": call_us[64]}


def _timing(args):
    from armjax.planning import trajectory

    given = {"velocity_scale": args.timing_scale, "acceleration": args.timing_acceleration}
    return trajectory.TimingConfig(**{k: v for k, v in given.items() if v is not None})


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--planners", default="RRTConnect,RRTstar,BITstar", help="comma-separated OMPL planner names")
    p.add_argument("--time-limit", type=float, default=1.0, help="s per OMPL plan")
    p.add_argument("--speed", type=float, default=0.5, help="fraction of the velocity limits paths are played at")
    p.add_argument("--play", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--timing-scale", type=float, default=None,
                   help="the TOPP-RA row's fraction of the velocity limits; default TimingConfig's")
    p.add_argument("--timing-acceleration", type=float, default=None,
                   help="the TOPP-RA row's acceleration limit (rad/s²); default TimingConfig's")
    p.add_argument("--tag", default=None)
    args = p.parse_args(argv)

    from armjax import envs, scenes

    names = args.planners.split(",")
    env = envs.make("arm_reach_obstacles", physics="mujoco")
    held = scenes.scene_set(env, args.episodes)
    results = _plan_all(env, held, names, args.time_limit, args.episodes)
    common = np.all([[p.found for p in r["plans"]] for r in results.values()], axis=0)
    rows = [_row(n, results[n], common) for n in names]
    if args.play:
        for row, n in zip(rows, names):
            row.update(_play(env, held, _actions(env, held, results[n]["plans"], args.speed)))
        rows.append({"planner": f"{names[0]} + TOPP-RA timing", **_play(
            env, held, _actions(env, held, results[names[0]]["plans"], args.speed, _timing(args)))})
    costs = _callback_costs(env, held)
    print(f"CPU: {cpu_model()}, {args.episodes} held-out scenes, OMPL time limit {args.time_limit} s")
    print_table(rows)
    print("validity callbacks: " + ", ".join(f"{k} {v:,.0f}" for k, v in costs.items()))
    from armjax.planning import planners, trajectory

    config = {**vars(args), "ompl": dataclasses.asdict(planners.OMPLConfig()),
              "spline": dataclasses.asdict(trajectory.SplineConfig()),
              "timing": dataclasses.asdict(_timing(args)), "scenes_all_solved": int(common.sum())}
    write_results("planners", rows, config, tag=args.tag, callbacks=costs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
