"""Deployment on a simulated arm: the robot-side loop's figures.

    python benchmarks/deploy.py --run runs/<arm_reach_obstacles> [--track runs/<arm_track>] \\
        [--episodes 1000] [--realtime-steps 10000]

Three sections, each on the same held-out scenes the compiled evaluation plays:

* parity: the compiled evaluation (`armjax.scenes.evaluate_run`; for a
  tracking policy `armjax.planning.stack.run`, the whole stack) against the
  `Controller` (exported policy, NumPy task model, safety checker, no
  shaping) run as fast as it goes (no inference deadline): success, collisions, and the collisions
  the controller has that the compiled evaluation does not;
* shaping: the controller with none / ruckig / exponential shaping: success,
  and the peak acceleration and jerk of the commanded setpoints and of the
  measured joint motion;
* latency: the controller paced to the wall clock at 50 Hz policy / 500 Hz
  servo for `--realtime-steps` policy steps (reach policy, and the stack),
  the simulated arm in a process of its own on its own clock (as a robot
  runs: `armjax.deploy.remote`): latency per stage (p50, p99, max) and
  deadline misses.

Writes `benchmarks/results/deploy_<section>-<machine>.json`; with `--adapted runs/<run>` (one
`python -m armjax deploy adapt` wrote) its before/after table too.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import jax
import numpy as np

from armjax import envs, safety, scenes
from armjax.artifacts import load_run
from armjax.deploy import adapt, rehearse
from armjax.deploy.controller import ControllerConfig
from armjax.deploy.shaping import ShapingConfig
from armjax.evaluate import make_actor, rollout_episodes
from armjax.planning import stack
from armjax.planning.bank import plan_bank
from benchmarks.common import print_table, write_results

SECTIONS = ("parity", "shaping", "latency", "adapt")


def _peaks(trace, dt: float) -> dict[str, float]:
    """Peak |acceleration| and |jerk| (any joint) of the commanded and the measured motion."""
    out = {}
    for name, q in (("commanded", trace.command), ("measured", trace.qpos)):
        if len(q) < 4:
            continue
        acc = np.diff(q, 2, axis=0) / dt ** 2
        out[f"peak_acc_{name}"] = float(np.abs(acc).max())
        out[f"peak_jerk_{name}"] = float(np.abs(np.diff(acc, axis=0)).max() / dt)
    return out


def _play_all(r: rehearse.Rehearsal, scene_list: list, peaks: bool = False) -> tuple[list, dict]:
    """Every scene through the controller; (episodes, the largest peaks over them)."""
    episodes, worst = [], {}
    for scene in scene_list:
        episodes.append(rehearse.play(r, scene))
        if peaks:
            for k, v in _peaks(r.robot.trace(), r.controller.config.servo_dt).items():
                worst[k] = max(worst.get(k, 0.0), v)
    return episodes, worst


def _compiled(run, episodes: int, track: bool, rules: safety.SafetyRules | None) -> dict[str, np.ndarray]:
    """The compiled evaluation's per-scene success and collision, every command
    through the JAX checker where `rules` are given: the run's held-out scenes,
    or for a tracker the stack's (`planning.stack.run`'s steps)."""
    env = run.env
    states = None
    if track:
        plain = envs.make(stack.HELD_OUT_TASK, physics=run.env.config.physics)
        bank, _ = plan_bank(plain, stack.held_out(plain, episodes, False), progress=False)
        env, states = stack.tracking_states(run.env, bank, Path(run.directory))
    act = make_actor(run.trainer, run.params, run.obs_stats, True)
    if rules is not None:
        act = safety.filtered_actor(env, act, rules)
    states = scenes.scene_set(env, episodes) if states is None else states
    out = jax.jit(lambda s, k: rollout_episodes(env, act, k, episodes, states=s)[0])(
        states, jax.random.PRNGKey(scenes.HELDOUT_SEED + 1))
    return {k: np.asarray(out[k]) > 0 for k in ("success", "collision")}


# as fast as it runs, without the inference deadline: what a wall-clock
# deadline means is the latency section's, not an evaluation's on a busy host
FAST = ControllerConfig(realtime=False, inference_budget=1.0)


def parity(run, episodes: int, track: bool, directory: Path) -> dict:
    """Compiled evaluation against the controller, no shaping, on the same scenes."""
    config = rehearse.DeployConfig(shaping=ShapingConfig(kind="none"), controller=FAST)
    r = rehearse.build(run, config, directory)
    plain, checked = _compiled(run, episodes, track, None), _compiled(run, episodes, track, config.rules)
    played, _ = _play_all(r, rehearse.held_out_scenes(r.scene_env, episodes))
    doc = rehearse.report(r, played, 0.0)
    collided = np.asarray([e.outcome == "collision" for e in played])
    success = np.asarray([e.outcome == "success" for e in played])
    return {"section": "parity", "policy": "stack" if track else "reach", "episodes": episodes,
            "compiled_success": float(plain["success"].mean()), "compiled_collision": float(plain["collision"].mean()),
            "compiled_checked_success": float(checked["success"].mean()),
            "compiled_checked_collision": float(checked["collision"].mean()),
            "controller_success": doc["success_rate"], "controller_collision": doc["collision_rate"],
            "new_collisions": int((collided & ~plain["collision"]).sum()),
            "new_collisions_vs_checked": int((collided & ~checked["collision"]).sum()),
            "same_success_as_checked": float(np.mean(success == checked["success"])),
            "controller_outcomes": doc["outcomes"], "events": doc["events"]}


def shaping(run, episodes: int, track: bool, directory: Path) -> list[dict]:
    rows = []
    for kind in ("none", "ruckig", "exponential"):
        config = rehearse.DeployConfig(shaping=ShapingConfig(kind=kind), controller=FAST)
        r = rehearse.build(run, config, directory)
        played, worst = _play_all(r, rehearse.held_out_scenes(r.scene_env, episodes), peaks=True)
        doc = rehearse.report(r, played, 0.0)
        rows.append({"section": "shaping", "policy": "stack" if track else "reach", "shaping": kind,
                     "episodes": episodes, "success": doc["success_rate"], "collision": doc["collision_rate"],
                     **worst})
    base = rows[0]
    for row in rows:
        row["jerk_reduction_measured"] = base["peak_jerk_measured"] / max(row["peak_jerk_measured"], 1e-12)
    return rows


def realtime(run, steps: int, track: bool, directory: Path, rt_priority: int | None = None) -> list[dict]:
    """The controller at the wall clock's pace until `steps` policy steps have run:
    one summary row, then one row per loop and stage."""
    controller = ControllerConfig(rt_priority=rt_priority)
    r = rehearse.build(run, rehearse.DeployConfig(robot="process", controller=controller), directory)
    scene_list = rehearse.held_out_scenes(r.scene_env, 1000)
    played, i = [], 0
    try:
        while r.controller.timing.cycles["policy"] < steps:
            played.append(rehearse.play(r, scene_list[i % len(scene_list)]))
            i += 1
    finally:
        r.close()
    doc = rehearse.report(r, played, 0.0)
    rehearse.print_report(doc)
    policy = "stack" if track else "reach"
    summary = {"policy": policy, "loop": "all", "stage": "summary", "rt_priority": rt_priority,
               "load_average_1min": os.getloadavg()[0], "policy_steps": doc["policy_steps"],
               "servo_ticks": doc["servo_ticks"], "misses_policy": doc["deadline_misses"]["policy"],
               "misses_servo": doc["deadline_misses"]["servo"], "episodes": doc["episodes"],
               "success": doc["success_rate"], "events": doc["events"]}
    return [summary] + [{"policy": policy, **row} for row in doc["latency"]]


def adaptation(adapted: Path) -> list[dict]:
    """The rows `deploy adapt` wrote into its fine-tuned run (adapt.json)."""
    doc = json.loads((adapted / "adapt.json").read_text())
    estimate = ",".join(f"{k}={v:.3g}" for k, v in doc["estimate"].items() if k in ("mass_scale", "latency"))
    return [{"policy": r["policy"], "arm": r["arm"], "success": r["success_rate"], "collision": r["collision_rate"],
             "timeouts": r["timeouts"], "mismatch": adapt.describe(adapt.Mismatch(**doc["mismatch"])),
             "estimate": estimate, "fine_tune_steps": doc["fine_tune_steps"],
             # where the fine-tune ran, when not where the rest did (a GPU, say)
             "fine_tuned_on": doc.get("fine_tune_machine", "this machine"), "run": r["run"]} for r in doc["rows"]]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, default=None, help="a reach policy's run directory")
    p.add_argument("--track", type=Path, default=None, help="an arm_track run directory: the stack too")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--realtime-steps", type=int, default=10_000)
    p.add_argument("--adapted", type=Path, default=None, help="a run `deploy adapt` wrote: its before/after table")
    p.add_argument("--sections", nargs="+", default=list(SECTIONS), choices=SECTIONS)
    p.add_argument("--rt-priority", type=int, default=None,
                   help="latency: the controller at this SCHED_FIFO priority (1-99; needs CAP_SYS_NICE)")
    p.add_argument("--tag", default=None)
    args = p.parse_args(argv)
    rows: dict[str, list[dict]] = {name: [] for name in args.sections}
    for path, track in ((args.run, False), (args.track, True)):
        if path is None:
            continue
        run, directory = load_run(path), Path(path) / "deploy"
        if "parity" in rows:
            rows["parity"].append(parity(run, args.episodes, track, directory))
        if "shaping" in rows:
            rows["shaping"] += shaping(run, args.episodes, track, directory)
        if "latency" in rows:
            rows["latency"] += realtime(run, args.realtime_steps, track, directory, args.rt_priority)
    if "adapt" in rows and args.adapted is not None:
        rows["adapt"] = adaptation(args.adapted)
    config = {k: str(v) for k, v in vars(args).items()}
    for name, section in rows.items():
        if section:
            print_table([{k: v for k, v in row.items() if not isinstance(v, (list, dict))} for row in section])
            write_results(f"deploy_{name}", section, config, tag=args.tag)
    return 0


if __name__ == "__main__":
    sys.exit(main())
