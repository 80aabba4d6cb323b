"""Planner-guided PPO against its parts, on the held-out obstacle scenes.

    python benchmarks/hierarchy.py --track runs/<arm_track run> --ppo runs/<arm_reach_obstacles run>
    python benchmarks/hierarchy.py ... --episodes 1000 --hard 200
    python benchmarks/hierarchy.py --track runs/<arm_track_workspace run> --ppo runs/<arm_reach_obstacles_workspace run>

The scenes are the PPO run's task's (arm_reach_obstacles, or
arm_reach_obstacles_workspace across the whole workspace). Three rows per
scene set: the obstacle policy alone, the planner alone (IK on
the Cartesian target → OMPL → spline + TOPP-RA, replayed open loop), and the
planner with the tracking policy following its trajectory. The sets: the 1000
held-out scenes, and a hard set whose obstacles sit on the end effector's
straight line to the target and cut the straight joint-space line from start
to goal (`armjax.planning.stack.held_out`); a hard scene is kept only where a plan exists
with a generous budget (10 s), so that it is known to be feasible. Columns:
success, collisions by kind, path length in joint space (rad) and Cartesian
space (m), time to target (s, first entry into the radius), planning time.
Two more rows on the standard set push the arm mid-path (joint angles and
commanded targets moved together, as a hand moves a compliant arm): the
replayed plan then runs from the wrong place, the tracking policy steers back.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import print_table, write_results  # noqa: E402

GENEROUS_S = 10.0


def _row(name: str, label: str, result: dict, dt: float, planning: dict | None) -> dict:
    step = result.get("reach_step_p50")
    row = {
        "set": name, "method": label, "episodes": result["episodes"], "success": result["success_rate"],
        "collision": result["collision_rate"],
        **{k: result.get(f"collision_{k}_rate") for k in ("table", "self", "obstacle")},
        "path_joint_rad": result["path_joint_rad_p50"], "path_cartesian_m": result["path_cartesian_m_p50"],
        "time_to_target_s": None if step is None else step * dt,
    }
    if planning:
        row.update(planned=planning["planned"], plan_ms_p50=planning["plan_ms_p50"],
                   plan_ms_p95=planning["plan_ms_p95"])
    return row


def _feasible(env, held, bank, stats, config):
    """The hard set's scenes with a plan, at the standard budget or the generous one."""
    import jax
    import numpy as np

    from armjax.planning import bank as banks

    keep = stats.planned.copy()
    missing = np.nonzero(~keep)[0]
    if len(missing):
        generous = dataclasses.replace(config, ompl=dataclasses.replace(config.ompl, time_limit=GENEROUS_S))
        sub = jax.tree.map(lambda x: x[missing], held)
        _, again = banks.plan_bank(env, sub, generous, progress=False)
        keep[missing] = again.planned
    return keep


def evaluate_set(name: str, n: int, hard: bool, runs: dict, config, tmp: Path, push=None) -> list[dict]:
    import jax

    from armjax.evaluate import make_actor
    from armjax.planning import bank as banks, stack

    ppo, track_run = runs["ppo"], runs["track"]
    # the PPO run's task with its own settings: the scenes' states carry its metrics
    plain = ppo.env
    held = stack.held_out(plain, n, hard)
    bank, stats = banks.plan_bank(plain, held, config)
    if hard:
        keep = _feasible(plain, held, bank, stats, config)
        held, bank, stats = jax.tree.map(lambda x: x[keep], held), banks.select(bank, keep), stats.subset(keep)
    planning, dt = stats.summary(), plain.config.ctrl_dt
    rows = [_row(name, "PPO alone", stack.play(ppo.env, make_actor(ppo.trainer, ppo.params, ppo.obs_stats, True),
                                               held), dt, None),
            _row(name, "planner alone (open loop)", stack.play(plain, stack.open_loop(plain, bank), held), dt,
                 planning)]
    env, states = stack.tracking_states(track_run.env, bank, tmp)
    actor = make_actor(track_run.trainer, track_run.params, track_run.obs_stats, True)
    rows.append(_row(name, "planner + tracking policy", stack.play(env, actor, states), dt, planning))
    if push is not None:
        at, delta = push
        rows.append(_row(name, f"planner alone, pushed at step {at}",
                         stack.play(stack.Pushed(plain, at, delta), stack.open_loop(plain, bank), held), dt, None))
        rows.append(_row(name, f"planner + tracking policy, pushed at step {at}",
                         stack.play(stack.Pushed(env, at, delta), actor, states), dt, None))
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--track", type=Path, required=True, help="a trained arm_track run")
    p.add_argument("--ppo", type=Path, required=True,
                   help="a trained arm_reach_obstacles (or arm_reach_obstacles_workspace) run: its task's scenes")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--hard", type=int, default=200, help="hard-set scenes (0: none)")
    p.add_argument("--planner", default="RRTConnect")
    p.add_argument("--push-step", type=int, default=15, help="the disturbance rows: push at this control step")
    p.add_argument("--push", type=float, nargs="+", default=[0.0, 0.15, -0.15, 0.0, 0.0, 0.0],
                   help="rad per joint, angles and commanded targets alike (empty: no push rows)")
    p.add_argument("--tag", default=None)
    args = p.parse_args(argv)

    from armjax.artifacts import load_run
    from armjax.planning import stack

    config = stack.BankConfig(ompl=stack.OMPLConfig(planner=args.planner))
    runs = {"ppo": load_run(args.ppo), "track": load_run(args.track)}
    with tempfile.TemporaryDirectory() as tmp:
        push = (args.push_step, args.push) if any(args.push) else None
        rows = evaluate_set("standard", args.episodes, False, runs, config, Path(tmp), push)
        if args.hard:
            rows += evaluate_set("hard", args.hard, True, runs, config, Path(tmp))
    print_table(rows)
    write_results("hierarchy", rows, {**{k: str(v) for k, v in vars(args).items()},
                                      "config": dataclasses.asdict(config)}, tag=args.tag)
    return 0


if __name__ == "__main__":
    sys.exit(main())
