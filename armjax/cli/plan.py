"""The planner-guided stack: plan a training bank, or play the whole stack on held-out scenes.

    python -m armjax plan bank -o banks/arm_track.npz [key=value ...]
    python -m armjax plan run runs/<track policy> [--video out.mp4] [--json out.json] [key=value ...]

Examples:
    python -m armjax plan bank -o banks/arm_track.npz planning.workers=2
    python -m armjax plan bank -o banks/arm_track_workspace.npz env=arm_reach_obstacles_workspace
    python -m armjax plan run runs/<policy> planning.episodes=1000 --video stack.mp4
    python -m armjax plan run runs/<policy> env=arm_reach_obstacles_workspace planning.timing.acceleration=4

`bank` plans `planning.scenes` training scenes of the task (IK → OMPL →
spline + TOPP-RA) from `planning.scene_seed` and writes those with a plan
for `arm_track`. `run` plays the whole stack on `planning.episodes`
held-out scenes of the task (`planning.hard`: the hard set): each scene's
Cartesian target goes through IK, OMPL and the timing, and the tracking
policy follows the trajectory; it prints (and with --json writes) success,
collisions by kind and planning time.

key=value: overrides of the run's config tree, as `python train.py` takes
them: `env=<task>` the task whose scenes are planned (default
arm_reach_obstacles), `planning.*` the planning (armjax/planning/config.py:
planning.ik.*, ompl.*, spline.*, timing.*, scenes, scene_seed, episodes,
hard, workers). Across the workspace, plans timed at 4 rad/s²
(`planning.timing.acceleration=4`) halve the collisions of the default 8.
Exit codes: 0 done, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, NoReturn

from armjax import config
from armjax.planning import stack

COMMANDS = ("bank", "run")
PROG = "python -m armjax plan"


class _BadInput(Exception):
    """A command line argparse rejects: reported as one `error:` line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise _BadInput(f"{message} (see {PROG} --help)")


def _parser(command: str) -> _Parser:
    p = _Parser(prog=f"{PROG} {command}", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    if command == "bank":
        p.add_argument("-o", "--output", type=Path, required=True, help="the bank file (.npz) to write")
    else:
        p.add_argument("run_dir", type=Path, help="a trained tracking policy (env=arm_track...)")
        p.add_argument("--video", type=Path, default=None, help="an mp4 of the first episodes: plan and execution")
        p.add_argument("--video-episodes", type=int, default=4)
        p.add_argument("--json", type=Path, default=None, help="also write the printed figures here")
    p.add_argument("overrides", nargs="*", default=[], metavar="key=value", help="env=<task>, planning.* ...")
    return p


def parse(argv: list[str]) -> tuple[str, argparse.Namespace]:
    """(the command, its arguments); `_BadInput` naming what is wrong."""
    if not argv or argv[0] not in COMMANDS:
        given = f"unknown command {argv[0]!r}; " if argv else ""
        raise _BadInput(f"{given}choose a command, {' or '.join(COMMANDS)} (see {PROG} --help)")
    command = argv[0]
    # intermixed: the flags may come before, between or after the overrides
    args = _parser(command).parse_intermixed_args(argv[1:])
    bad = [o for o in args.overrides if "=" not in o or o.startswith("=")]
    if bad:
        raise _BadInput(f"{bad[0]!r} is not a key=value override (e.g. planning.workers=2)")
    if getattr(args, "video_episodes", 1) < 1:
        raise _BadInput(f"--video-episodes={args.video_episodes}: must be >= 1")
    return command, args


def with_task(given: list[str]) -> list[str]:
    """`given`, with the held-out task as the env unless one is chosen: the
    stack plans around obstacles, which the config's default task has none of."""
    if any(o.lstrip("+").split("=", 1)[0] == "env" for o in given):
        return list(given)
    return [f"env={stack.HELD_OUT_TASK}", *given]


def execute(command: str, args: argparse.Namespace) -> dict[str, Any]:
    """The command's figures; ValueError or FileNotFoundError on a bad setting or path."""
    cfg = config.compose(with_task(args.overrides))
    if command == "bank":
        return stack.write_training_bank(args.output, cfg.env, cfg.planning)
    return stack.run(args.run_dir, cfg.env, cfg.planning, args.video, args.video_episodes)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["-h"], ["--help"]):
        print(__doc__)
        return 0
    try:
        command, args = parse(argv)
        summary = execute(command, args)
    except SystemExit as e:  # --help of a command: argparse printed it
        return int(e.code or 0)
    except (_BadInput, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    text = json.dumps(summary, indent=2)
    print(text)
    if getattr(args, "json", None):
        args.json.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
