"""Deploy a trained run: export its policy, rehearse it on a simulated arm, adapt it.

    python -m armjax deploy export runs/foo [--format onnx|numpy|both]   # writes and verifies policy.onnx/.npz
    python -m armjax deploy run runs/foo --robot sim [--mismatch mass_scale=1.3,latency=2] [--seconds 60]
    python -m armjax deploy adapt runs/foo --mismatch mass_scale=1.3,latency=2   # identify, fine-tune, compare
    python -m armjax deploy safety runs/foo --min-clearance 0 0.01   # held-out scenes, checker off / on
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

import numpy as np

from armjax import deploy, safety, scenes
from armjax.deploy import adapt, rehearse
from armjax.deploy.controller import ControllerConfig
from armjax.deploy.shaping import SHAPERS, ShapingConfig
from armjax.artifacts import Run
from armjax.cli.runs import load


# format -> (suffix, writer)
EXPORT_FORMATS = {"onnx": (".onnx", deploy.export_onnx), "numpy": (".npz", deploy.export_numpy)}


def export(run: Run, output: Path, fmt: str, check_episodes: int) -> int:
    """Writes the policy in `fmt` (or both) at `output` with each format's suffix,
    and checks every file on held-out observations; 0 if all agree with JAX."""
    obs = np.asarray(scenes.scene_set(run.env, check_episodes).obs)
    ok = True
    for name in EXPORT_FORMATS if fmt == "both" else (fmt,):
        suffix, write = EXPORT_FORMATS[name]
        path = write(run, output.with_suffix(suffix))
        check = deploy.verify(run, path, obs)
        print(f"wrote {path} ({path.stat().st_size:,} bytes); {check.line()}")
        ok &= check.ok
    return 0 if ok else 1


def run_robot(run: Run, args: argparse.Namespace) -> int:
    """The policy through the robot-side loop on held-out scenes: the report, printed and written."""
    config = rehearse.DeployConfig(runtime=args.runtime, shaping=ShapingConfig(kind=args.shaping),
                                   controller=ControllerConfig(realtime=not args.fast),
                                   mismatch=args.mismatch, robot=args.robot)
    r = rehearse.build(run, config, args.run_dir / "deploy")
    pace = "as fast as it runs" if args.fast else "paced to the wall clock"
    print(f"{run.config.env.name} policy {args.run_dir} on the simulated arm "
          f"({adapt.describe(args.mismatch)}), {args.runtime}, shaping {args.shaping}, {pace}")
    try:
        doc = rehearse.rehearse(r, rehearse.held_out_scenes(r.scene_env, args.episodes), args.seconds, log=args.log)
    finally:
        r.close()
    rehearse.print_report(doc)
    if args.json:
        args.json.write_text(json.dumps({"benchmark": "deploy_run", "run": str(args.run_dir), **doc}, indent=2) + "\n")
    return 0


def _run_arguments(r: argparse.ArgumentParser) -> None:
    r.add_argument("run_dir", type=Path)
    r.add_argument("--robot", choices=rehearse.ROBOTS, default="sim",
                   help="sim: MuJoCo C behind RobotInterface, stepped by the commands; process: the same in a "
                        "process of its own at the servo rate, as a robot runs (a driver of your own: "
                        "armjax.deploy.Controller)")
    r.add_argument("--mismatch", type=adapt.mismatch_argument, default=deploy.Mismatch(),
                   help=f"how the simulated arm differs, key=value,...; keys: {', '.join(adapt.MISMATCH_KEYS)}")
    r.add_argument("--seconds", type=float, default=60.0, help="wall time to run episodes for")
    r.add_argument("--episodes", type=int, default=1000, help="at most this many held-out scenes")
    r.add_argument("--runtime", choices=rehearse.POLICY_RUNTIMES, default="onnx")
    r.add_argument("--shaping", choices=SHAPERS, default=ShapingConfig.kind)
    r.add_argument("--fast", action="store_true", help="run as fast as it goes instead of at the wall clock")
    r.add_argument("--log", type=Path, default=None, help="a JSONL file of every policy cycle and episode")
    r.add_argument("--json", type=Path, default=None, help="also write the report here")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m armjax deploy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("export", help="write the policy as ONNX and/or NumPy and check each file against JAX")
    e.add_argument("run_dir", type=Path)
    e.add_argument("-o", "--output", type=Path, default=None,
                   help="default: <run_dir>/policy.onnx and .npz (the suffix follows the format)")
    e.add_argument("--format", choices=tuple(EXPORT_FORMATS) + ("both",), default="both")
    e.add_argument("--check-episodes", type=int, default=64, help="held-out scenes whose observations check it")
    _run_arguments(sub.add_parser("run", help="read → observe → infer → check → shape → command on a robot"))
    adapt.add_arguments(sub.add_parser("adapt", help="record on a mismatched arm, identify it, fine-tune, compare"))
    s = sub.add_parser("safety", help="held-out scenes with the safety checker off and on")
    s.add_argument("run_dir", type=Path)
    s.add_argument("--episodes", type=int, default=1000)
    s.add_argument("--min-clearance", type=float, nargs="+", default=[safety.SafetyRules.min_clearance],
                   help="one checker per value (m); the other rules at their defaults")
    s.add_argument("--json", type=Path, default=None, help="also write the table here")
    args = p.parse_args(argv)
    if args.command == "adapt":
        return adapt.run_cli(args)

    try:
        run = load(args.run_dir)
        if args.command == "run":
            return run_robot(run, args)
        if args.command == "export":
            return export(run, args.output or args.run_dir / "policy.onnx", args.format, args.check_episodes)
        filters = {f"min_clearance={m}": safety.SafetyRules(min_clearance=m) for m in args.min_clearance}
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    rows = {"off": scenes.evaluate_run(run, args.episodes)}
    rows.update({k: scenes.evaluate_run(run, args.episodes, safety=cfg) for k, cfg in filters.items()})
    table = [{"filter": k, "success_rate": r["success_rate"], "collision_rate": r["collision_rate"],
              "timeouts": r["failures"]["timeouts"],
              "min_clearance_p5_m": r.get("min_clearance_percentiles_m", {}).get("5")} for k, r in rows.items()]
    print(f"{run.config.env.name} policy {args.run_dir}, {args.episodes} held-out scenes")
    print(f"{'filter':20s} {'success':>8s} {'collision':>10s} {'timeouts':>9s} {'clearance p5 (m)':>17s}")
    for t in table:
        p5 = float("nan") if t["min_clearance_p5_m"] is None else t["min_clearance_p5_m"]
        print(f"{t['filter']:20s} {t['success_rate']:8.1%} {t['collision_rate']:10.1%} {t['timeouts']:9d} {p5:17.4f}")
    if args.json:
        doc = {"benchmark": "safety", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
               "run": str(args.run_dir), "episodes": args.episodes, "rows": table, "scenes": rows}
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
