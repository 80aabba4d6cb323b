"""URDF to MJCF conversion from the command line.

    python -m armjax mjcf convert mjcf/aubo_i5.urdf -o mjcf/aubo_i5.xml

Without -o the MJCF is printed to stdout. Bad input exits with status 2 and
a one-line message on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from armjax.urdf import ConvertConfig, convert_urdf


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m armjax mjcf",
                                     description="URDF to MJCF conversion for armjax.")
    sub = parser.add_subparsers(dest="command", required=True)
    conv = sub.add_parser("convert", help="convert a URDF into MJCF")
    conv.add_argument("urdf", type=Path)
    conv.add_argument("-o", "--output", type=Path,
                      help="output .xml (default: print to stdout)")
    conv.add_argument("--home", type=float, nargs="+", help="home joint angles")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        xml = convert_urdf(args.urdf, ConvertConfig(home=args.home))
    except ValueError as exc:  # URDFError is a ValueError
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.output is None:
        sys.stdout.write(xml)
    else:
        args.output.write_text(xml)
        print(f"wrote {args.output}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
