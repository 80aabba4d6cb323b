"""The package imports one way: each module only from its own layer or below,
with no import cycles, and function-level imports only where they keep an
optional or slow dependency out of `import armjax`."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "armjax"
# lowest first; a module may import from its own layer and the ones before it
LAYERS = (
    ("schema", "normalize", "geometry", "scalars", "compile_cache", "rundir"),  # pure helpers, the compile cache, run directories' locks and atomic writes
    ("physics", "kinematics", "clearance", "clearance_numba", "urdf", "mjcf", "self_collision", "robots"),  # the arm: integrators, kinematics, its own collisions
    ("envs",),  # tasks: reset / step
    ("spaces", "curriculum", "adapters"),  # what sits on an env: actions, schedules, other RL stacks
    ("safety",),  # the checker's rules over a state and a command (JAX and NumPy twins)
    ("ppo",),  # the compiled trainer
    ("parallel", "checkpoint", "evaluate"),  # around the trainer: devices, state on disk, rollouts
    ("planning.config", "config"),  # settings: the stack's (pure Python), the run's -> env, space, trainer
    ("artifacts",),  # run directories: Run, load_run, metrics
    ("render",),  # what is done with a trained run
    ("scenes",),  # held-out scene sets, played with or without the safety filter
    ("planning",),  # IK, planners and trajectories, and the planner-guided stack played on scenes
    ("runner", "sweep"),  # the host loop; sweeps of it through Hydra's sweeper and launcher
    ("deploy",),  # off the trainer: export, safety on the robot side, shaping, the real-time loop, adaptation
    ("cli", "__main__"),  # command lines
)
# function-level imports kept on purpose: optional extras, and backends that
# cost seconds to import but serve one configuration
LAZY = {"onnx", "onnxruntime", "numba", "tqdm", "tensorboardX", "imageio", "armjax.physics.mjx",
        "armjax.physics.mujoco_batch", "armjax.physics.chain",
        "armjax.clearance_numba", "armjax.deploy.kernels_numba"}  # Numba's kernels


def _layer(module: str) -> int:
    """The layer of a module's own entry (`planning.config`), else its package's (`planning`)."""
    inner = module.split(".", 1)[1] if "." in module else module
    for name in (".".join(inner.split(".")[:2]), inner.split(".")[0]):
        for i, names in enumerate(LAYERS):
            if name in names:
                return i
    raise AssertionError(f"module {module} is in no layer of tests/test_layers.py: add it to LAYERS")


def _module_name(path: Path, root: Path = PACKAGE) -> str:
    parts = ("armjax",) + path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, module: str) -> list[tuple[str, bool]]:
    """(imported armjax module or top-level package, inside a function?) for every import."""
    tree = ast.parse(path.read_text())
    nested = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
              for n in ast.walk(f) if isinstance(n, (ast.Import, ast.ImportFrom))}
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            # `from armjax.envs import rng` imports the module armjax.envs.rng,
            # `from armjax.envs.base import Env` the module armjax.envs.base
            names = [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        out += [(n, id(node) in nested) for n in names]
    return out


def import_graph(root: Path = PACKAGE) -> dict[str, list[tuple[str, bool]]]:
    """armjax module -> its imports (function-level marked)."""
    return {_module_name(p, root): _imports(p, _module_name(p, root)) for p in sorted(root.rglob("*.py"))}


def _target(name: str, modules: set[str]) -> str | None:
    """The armjax module an import name refers to (the longest known prefix)."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def cycles(graph: dict[str, list[tuple[str, bool]]]) -> list[list[str]]:
    """Import cycles among armjax modules (top-level imports; a package imports its __init__)."""
    modules = set(graph)
    edges = {m: {t for n, lazy in imps if not lazy and (t := _target(n, modules)) and t != m}
             for m, imps in graph.items()}
    found, state = [], {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = "open"
        for t in sorted(edges[m]):
            if state.get(t) == "open":
                found.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t, stack + [t])
        state[m] = "done"

    for m in sorted(modules):
        if m not in state:
            visit(m, [m])
    return found


def violations(graph: dict[str, list[tuple[str, bool]]]) -> list[str]:
    modules = set(graph)
    out = []
    for m, imps in graph.items():
        for name, lazy in imps:
            target = _target(name, modules)
            if target is not None and target != "armjax" and _layer(target) > _layer(m):
                out.append(f"{m} imports {target}, a higher layer")
            if lazy and not any(name == x or name.startswith(x + ".") for x in LAZY):
                out.append(f"{m} imports {name} inside a function (only optional or slow dependencies may)")
    return out


def test_every_module_imports_only_its_layer_and_below():
    assert violations(import_graph()) == []


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def test_a_reintroduced_cycle_is_caught(tmp_path):
    """The check works: a copy of the package with a safety <-> scenes cycle fails it."""
    import shutil

    copy = tmp_path / "armjax"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    safety = copy / "safety.py"
    safety.write_text(safety.read_text() + "\nfrom armjax import scenes  # noqa\n")
    graph = import_graph(copy)
    # the cycle, from whichever of its modules the search meets first
    assert any(set(c) == {"armjax.safety", "armjax.scenes"} and len(c) == 3 for c in cycles(graph))
    assert "armjax.safety imports armjax.scenes, a higher layer" in violations(graph)


@pytest.mark.parametrize("module", ["armjax.cli.train", "armjax.envs.reach.env"])
def test_known_modules_have_layers(module):
    assert _layer(module) >= 0
