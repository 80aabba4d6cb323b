"""`python -m armjax.planning {bank,run} ...`: the old command line, now `python -m armjax plan`.

Its flags become the new command's overrides, so the command lines written
down with results still run:

    --env / --task T       env=T
    --scenes N             planning.scenes=N
    --seed S               planning.scene_seed=S
    --episodes N           planning.episodes=N
    --hard                 planning.hard=true
    --planner P            planning.ompl.planner=P
    --acceleration A       planning.timing.acceleration=A
    --workers W            planning.workers=W

-o, --video, --video-episodes and --json stay flags. The new command runs in
this process's place (`os.execv`): the planning package sits below the
command lines and imports none of them.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys

# an old flag -> the override key the new command takes for it
OVERRIDES = {"env": "env", "task": "env", "scenes": "planning.scenes", "seed": "planning.scene_seed",
             "episodes": "planning.episodes", "planner": "planning.ompl.planner",
             "acceleration": "planning.timing.acceleration", "workers": "planning.workers"}
# flags both commands keep
KEPT = {"output": "-o", "video": "--video", "video_episodes": "--video-episodes", "json": "--json"}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m armjax.planning", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                argument_default=argparse.SUPPRESS)  # only what is given is forwarded
    p.add_argument("command", choices=("bank", "run"))
    p.add_argument("run_dir", nargs="?")
    for flag in ("env", "task", "scenes", "seed", "episodes", "planner", "acceleration", "workers", "video",
                 "video-episodes", "json"):
        p.add_argument(f"--{flag}")
    p.add_argument("-o", "--output")
    p.add_argument("--hard", action="store_true")
    return p


def translate(argv: list[str]) -> list[str]:
    """The `python -m armjax plan` arguments of an old command line."""
    args = vars(_parser().parse_args(argv))
    out = [args.pop("command"), *([args.pop("run_dir")] if "run_dir" in args else [])]
    for name, value in args.items():
        if name in KEPT:
            out += [KEPT[name], value]
        elif name == "hard":
            out.append("planning.hard=true")
        else:
            out.append(f"{OVERRIDES[name]}={value}")
    return out


def main(argv: list[str] | None = None) -> int:
    new = ["-m", "armjax", "plan", *translate(list(sys.argv[1:] if argv is None else argv))]
    print(f"note: `python -m armjax.planning` is now `python {shlex.join(new)}`; running that", file=sys.stderr)
    sys.stderr.flush()
    os.execv(sys.executable, [sys.executable, *new])
    return 0  # not reached: the new command replaced this process


if __name__ == "__main__":
    sys.exit(main())
