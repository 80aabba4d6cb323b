"""The arm's allowed-collision matrix (which link pairs self-collision checks).

    python -m armjax acm                                   # print the matrix for aubo_i5
    python -m armjax acm --write mjcf/aubo_i5.acm.json     # and store it (the committed file)
    python -m armjax acm --model scene_reach --samples 1000000 --seed 3

A adjacent (parent/child links), T always touching, N never touching (both
sampling-based), C checked. Bad input exits with status 2 and a one-line
message on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from armjax import mjcf, self_collision
from armjax.self_collision import generate

PROG = "python -m armjax acm"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not usage + message
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="aubo_i5", help="model name in mjcf/ or path (default: aubo_i5)")
    p.add_argument("--samples", type=int, default=100_000, help="random joint configurations (default: 100000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the samples (default: 0)")
    p.add_argument("--margin", type=float, default=0.0, help="contact below this clearance, m (default: 0)")
    p.add_argument("--always", type=float, default=0.95,
                   help="'always touching' from this contact fraction on (default: 0.95)")
    p.add_argument("--write", type=Path, default=None, metavar="PATH", help="store the ACM as JSON")
    return p


def format_acm(acm: self_collision.ACM) -> str:
    """The matrix, the per-pair contact fractions and the self-colliding fraction."""
    names = acm.names
    width = max(len(n) for n in names) + 4
    cols = "".join(f"{j:>3d}" for j in range(len(names)))
    lines = [f"allowed-collision matrix of {acm.model or 'the model'}: {acm.samples} samples, "
             f"seed {acm.seed}, contact below {acm.margin:g} m, always touching from {acm.always:.0%}",
             "", " " * width + cols]
    for i, row in enumerate(acm.matrix()):
        lines.append(f"{i:>2d} {names[i]:<{width - 3}}" + "".join(f"{c:>3s}" for c in row))
    lines += ["", "A adjacent, T always touching, N never touching, C checked", "",
              f"{'pair':<{2 * width + 1}} {'':1s} {'contact':>8s} {'min clearance':>14s}"]
    for (i, j), r, f, m in zip(acm.all_pairs, acm.reasons, acm.fractions, acm.min_clearance):
        pair = f"{names[i]} - {names[j]}"
        lines.append(f"{pair:<{2 * width + 1}} {self_collision.LETTERS[r]:1s} {f:8.2%} {m:12.4f} m")
    lines += ["", f"self-colliding over the {len(acm.pairs)} checked pairs: {acm.self_colliding_fraction:.2%} "
              f"of the {acm.samples} uniform joint configurations ({acm.self_colliding})"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.samples < 1:
            raise ValueError(f"--samples {args.samples}: must be >= 1")
        if args.seed < 0:
            raise ValueError(f"--seed {args.seed}: must be >= 0")
        model = mjcf.load_model(args.model)
        acm = generate.compute_acm(model, samples=args.samples, seed=args.seed,
                                   margin=args.margin, always=args.always)
        if args.write is not None:
            generate.save_acm(acm, args.write)
    except (FileNotFoundError, ValueError, OSError) as e:
        print(f"{PROG}: error: {e}".replace("\n", " "), file=sys.stderr)
        return 2
    print(format_acm(acm))
    if args.write is not None:
        print(f"wrote {args.write}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
