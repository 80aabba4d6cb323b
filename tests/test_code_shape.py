"""The shape the code keeps (read from its source, nothing runs): every
function short enough to read at a glance, and the reach task a small core
whose optional parts are decided at construction, not in its step."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "armjax"
MAX_FUNCTION_LINES = 60
MAX_TASK_LINES = 150
MAX_CONFIG_IFS = 3  # per method of the task


def _functions(tree: ast.AST):
    return (n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)))


def _own_lines(fn: ast.AST) -> int:
    """A function's lines less those of the functions defined in it (a
    closure factory such as `make_train` is read closure by closure)."""
    nested = 0
    todo = list(ast.iter_child_nodes(fn))
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            nested += node.end_lineno - node.lineno + 1
        else:
            todo += ast.iter_child_nodes(node)
    return fn.end_lineno - fn.lineno + 1 - nested


def _config_ifs(fn: ast.AST) -> int:
    """Branches whose test reads `self` (decided when JAX traces the step)."""
    tests = []
    for node in ast.walk(fn):
        if isinstance(node, (ast.If, ast.IfExp, ast.While)):
            tests.append(node.test)
        elif isinstance(node, ast.comprehension):
            tests += node.ifs
    return sum(any(isinstance(x, ast.Name) and x.id == "self" for x in ast.walk(t)) for t in tests)


def test_every_function_is_short():
    long = [f"{path.relative_to(PACKAGE.parent)}:{fn.lineno} {fn.name} ({_own_lines(fn)} lines)"
            for path in sorted(PACKAGE.rglob("*.py")) for fn in _functions(ast.parse(path.read_text()))
            if _own_lines(fn) > MAX_FUNCTION_LINES]
    assert long == []


def test_the_reach_task_is_a_small_core():
    tree = ast.parse((PACKAGE / "envs" / "reach" / "env.py").read_text())
    task = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "ArmReach")
    assert task.end_lineno - task.lineno + 1 <= MAX_TASK_LINES
    branches = {fn.name: _config_ifs(fn) for fn in _functions(task)}
    assert max(branches.values()) <= MAX_CONFIG_IFS, branches
    assert branches["step_episode"] == 0  # every optional part is a component the step always calls
