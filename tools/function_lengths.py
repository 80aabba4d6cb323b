"""The longest functions in a package, by lines of their own.

    python tools/function_lengths.py [armjax] [--top 5]

A function's own lines are its source lines (docstring included, blank
lines not) minus those of the functions and classes nested in it: a
closure in the purejaxrl style counts for itself, not for its parent.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

FunctionNode = (ast.FunctionDef, ast.AsyncFunctionDef)


def _lines(node: ast.AST, source: list[str]) -> set[int]:
    return {i for i in range(node.lineno, node.end_lineno + 1) if source[i - 1].strip()}


def function_lengths(root: Path) -> list[tuple[int, str]]:
    """(own lines, "path:line name") for every function under `root`, longest first."""
    out = []
    for path in sorted(Path(root).rglob("*.py")):
        source = path.read_text().splitlines()
        tree = ast.parse("\n".join(source))
        for node in ast.walk(tree):
            if not isinstance(node, FunctionNode):
                continue
            own = _lines(node, source)
            for child in ast.walk(node):
                if child is not node and isinstance(child, FunctionNode + (ast.ClassDef,)):
                    own -= _lines(child, source)
            out.append((len(own), f"{path}:{node.lineno} {node.name}"))
    return sorted(out, reverse=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", nargs="?", default="armjax")
    p.add_argument("--top", type=int, default=5)
    args = p.parse_args(argv)
    for n, where in function_lengths(Path(args.root))[: args.top]:
        print(f"{n:4d}  {where}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
