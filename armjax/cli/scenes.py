"""Evaluate a trained run on a fixed held-out scene set.

    python -m armjax scenes runs/<name> [--episodes 1000] [--seed S] [--stochastic]
        [--set key=value ...]   # env overrides for the evaluation, e.g. perturbed dynamics
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

import yaml

from armjax import scenes
from armjax.cli.runs import load


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m armjax scenes", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=scenes.HELDOUT_SEED)
    p.add_argument("--stochastic", action="store_true")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="env overrides (YAML values), e.g. robust.mass_scale=[0.7,1.3] robust.action_delay=[2,2]")
    args = p.parse_args(argv)

    overrides: dict = {}
    for key, _, value in (item.partition("=") for item in args.set):
        *groups, leaf = key.split(".")  # robust.mass_scale: the robust group's mass_scale
        node = overrides
        for group in groups:
            node = node.setdefault(group, {})
        node[leaf] = yaml.safe_load(value)
    # stdout carries the JSON alone: whatever the libraries print on the way
    # goes to stderr
    with contextlib.redirect_stdout(sys.stderr):
        run = load(args.run_dir)
        env = scenes.env_like(run, **overrides) if overrides else None
        result = scenes.evaluate_run(run, args.episodes, args.seed, not args.stochastic, env)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
