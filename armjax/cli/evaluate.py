"""Evaluate a trained run: success, collisions, final distance over fresh episodes.

    python -m armjax evaluate runs/<name> [episodes=1000] [seed=12345] [--video out.mp4 [--fast-render]]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax

from armjax.cli.runs import load
from armjax.evaluate import evaluate
from armjax.render import render_policy_video


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m armjax evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path)
    p.add_argument("overrides", nargs="*", help="episodes=N seed=S")
    p.add_argument("--video", type=Path, default=None, help="write an mp4 of deterministic rollouts")
    p.add_argument("--video-episodes", type=int, default=4)
    p.add_argument("--fast-render", action="store_true", help="no shadows or reflections (about 4x faster on a CPU)")
    args = p.parse_args(argv)

    opts = {"episodes": 1000, "seed": 12345}
    for item in args.overrides:
        k, _, v = item.partition("=")
        if k not in opts or not v:
            p.error(f"bad argument {item!r}; valid: " + ", ".join(f"{k}=N" for k in opts))
        try:
            opts[k] = int(v)
        except ValueError:
            p.error(f"{k}={v}: must be an integer")
    if opts["episodes"] < 1 or opts["seed"] < 0:
        p.error(f"episodes={opts['episodes']} seed={opts['seed']}: need episodes >= 1 and seed >= 0")
    if args.video_episodes < 1:
        p.error(f"--video-episodes={args.video_episodes}: must be >= 1")

    try:
        run = load(args.run_dir)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    result = evaluate(run.env, run.trainer, run.params, run.obs_stats,
                      jax.random.PRNGKey(opts["seed"]), opts["episodes"])
    print(json.dumps(result, indent=2))
    if args.video:
        render_policy_video(run, args.video, episodes=args.video_episodes, seed=opts["seed"], fast=args.fast_render)
        print(f"wrote {args.video}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
