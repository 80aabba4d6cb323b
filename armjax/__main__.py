"""`python -m armjax <command> [args]`: the command-line tools in one place.

    python -m armjax train env=arm_reach ...        # as python train.py
    python -m armjax evaluate runs/<name> ...
    python -m armjax scenes runs/<name> ...
    python -m armjax deploy {export,safety} runs/<name> ...
    python -m armjax mjcf convert <urdf> -o <xml>
    python -m armjax acm [--model aubo_i5]           # the arm's allowed-collision matrix
    python -m armjax robot [<name or path>]          # what armjax reads off an arm (robot=)
    python -m armjax plan bank -o banks/<file>.npz [key=value ...]    # plan arm_track's training scenes
    python -m armjax plan run runs/<tracking policy> [key=value ...]  # the planner-guided stack, held out
"""

import importlib
import sys

COMMANDS = ("train", "evaluate", "scenes", "deploy", "mjcf", "acm", "plan", "robot")


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in COMMANDS:
        given = f"unknown command {args[0]!r}; " if args and args[0] not in ("-h", "--help") else ""
        print(f"{given}usage: python -m armjax {{{','.join(COMMANDS)}}} [args]", file=sys.stderr)
        return 0 if args and args[0] in ("-h", "--help") else 2
    return importlib.import_module(f"armjax.cli.{args[0]}").main(args[1:])


if __name__ == "__main__":
    sys.exit(main())
