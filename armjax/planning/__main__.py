"""The planner-guided stack from the command line.

    python -m armjax.planning bank -o banks/arm_track.npz [--scenes 8192] [--seed 1] [--workers 2]
    python -m armjax.planning run runs/<track_policy> [--episodes 1000] [--video out.mp4]
    python -m armjax.planning bank --env arm_reach_obstacles_workspace -o banks/arm_track_workspace.npz
    python -m armjax.planning run runs/<arm_track_workspace policy> --task arm_reach_obstacles_workspace --acceleration 4

`bank` plans training scenes for `arm_track` (IK → OMPL → spline + TOPP-RA).
`run` plays the whole stack on the held-out scenes of `--task`: each scene's
Cartesian target goes through IK, OMPL and the timing, and the tracking
policy follows the trajectory; it prints (and with --json writes) success,
collisions by kind and planning time. Across the workspace, plans timed at
4 rad/s² (`--acceleration 4`) halve the collisions of the default 8 (REPORT.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from armjax.planning import stack


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m armjax.planning", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    planning = argparse.ArgumentParser(add_help=False)  # the options both commands plan with
    planning.add_argument("--planner", default=stack.OMPLConfig.planner)
    planning.add_argument("--acceleration", type=float, default=stack.TimingConfig.acceleration,
                          help="TOPP-RA's joint acceleration limit, rad/s² (lower: ramps the servos follow closer)")
    planning.add_argument("--workers", type=int, default=1,
                          help="processes that plan scenes side by side (each starts in a few seconds)")
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("bank", parents=[planning], help="plan a scene bank for arm_track")
    b.add_argument("-o", "--output", type=Path, required=True)
    b.add_argument("--env", default="arm_reach_obstacles", help="the task whose scenes are planned")
    b.add_argument("--scenes", type=int, default=8192)
    b.add_argument("--seed", type=int, default=1, help="scene seed (the held-out set uses its own)")
    r = sub.add_parser("run", parents=[planning],
                       help="IK → OMPL → spline + TOPP-RA → tracking policy, on held-out scenes")
    r.add_argument("run_dir", type=Path)
    r.add_argument("--episodes", type=int, default=1000)
    r.add_argument("--task", default=stack.HELD_OUT_TASK, help="the task whose held-out scenes are played")
    r.add_argument("--hard", action="store_true", help="the hard set: an obstacle on the straight line")
    r.add_argument("--video", type=Path, default=None, help="an mp4 of the first episodes: plan and execution")
    r.add_argument("--video-episodes", type=int, default=4)
    r.add_argument("--json", type=Path, default=None)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.workers < 1:
            raise ValueError(f"--workers={args.workers}: must be >= 1")
        config = stack.BankConfig(ompl=stack.OMPLConfig(planner=args.planner),
                                  timing=stack.TimingConfig(acceleration=args.acceleration))
        if args.command == "bank":
            if args.scenes < 1:
                raise ValueError(f"--scenes={args.scenes}: must be >= 1")
            summary = stack.write_training_bank(args.output, args.env, args.scenes, args.seed, config, args.workers)
        else:
            summary = stack.run(args.run_dir, args.episodes, args.hard, config, args.video, args.video_episodes,
                                args.task, args.workers)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    text = json.dumps(summary, indent=2)
    print(text)
    if getattr(args, "json", None):
        args.json.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
