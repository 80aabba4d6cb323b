"""Deploy a trained run: an ONNX graph of its policy, and the safety filter's effect.

    python -m armjax deploy export runs/foo [--format onnx|numpy|both]   # writes and verifies policy.onnx/.npz
    python -m armjax deploy safety runs/foo --min-clearance 0 0.01   # held-out scenes, filter off / on
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

import numpy as np

from armjax import deploy, safety, scenes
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
    s = sub.add_parser("safety", help="held-out scenes with the safety checker off and on")
    s.add_argument("run_dir", type=Path)
    s.add_argument("--episodes", type=int, default=1000)
    s.add_argument("--min-clearance", type=float, nargs="+", default=[safety.SafetyRules.min_clearance],
                   help="one checker per value (m); the other rules at their defaults")
    s.add_argument("--json", type=Path, default=None, help="also write the table here")
    args = p.parse_args(argv)

    try:
        run = load(args.run_dir)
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
    print(f"{run.config['env']['name']} policy {args.run_dir}, {args.episodes} held-out scenes")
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
