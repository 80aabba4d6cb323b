"""JAX's persistent compilation cache, and the traced programs kept beside it.

Training (`armjax.runner`), the commands that read a run directory and the
benchmarks call `enable_compile_cache` before JAX's first compile, so that a
second start loads its programs instead of compiling them again.

The cache saves XLA's compile, not the tracing and lowering before it, which
Python pays on every start (seconds: the trainer's `iterate` and the final
evaluation are large programs). `trace` saves those too: a program is traced
once, exported (`jax.export`, StableHLO) and stored under the cache folder by
a key of everything the trace reads; a later start with the same key loads
it and lowers only the small call around it. Cold and warm starts run the
same exported program, so they train alike bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import os
import pickle
import re
import sys
from pathlib import Path
from typing import Any, Callable

import jax
from jax import export

from armjax.rundir import write_atomic

__all__ = ["enable_compile_cache", "Traced", "trace", "jitted", "code_fingerprint", "PROGRAMS"]

PROGRAMS = "armjax-programs"  # the traced programs' folder, inside the compile cache's
# what a trace reads besides the code and its arguments: the libraries that
# build the program, and the global settings that change what JAX traces
_LIBRARIES = ("jax", "jaxlib", "flax", "optax", "numpy", "mujoco", "mujoco-mjx")
_REFUSED = re.compile(r"serializ|custom call", re.IGNORECASE)  # what jax.export says when it refuses a program
_TRACE_FLAGS = ("jax_enable_x64", "jax_default_matmul_precision", "jax_threefry_partitionable",
                "jax_default_prng_impl", "jax_numpy_rank_promotion")


def enable_compile_cache(path: str | None) -> None:
    """Caches every compiled program under `path` (created if missing); no-op for None or ""."""
    if not path:
        return
    path = os.path.expanduser(path)
    Path(path).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    # every program, however quick to compile: a second start compiles nothing
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@dataclasses.dataclass(frozen=True)
class Traced:
    """One program, traced and exported: flat arguments in, flat results out,
    and the trees that turn them back into the caller's pytrees."""

    exported: export.Exported
    in_tree: Any  # PyTreeDef of the argument tuple
    out_tree: Any  # PyTreeDef of the result
    # how it is compiled (not stored: the caller's, on every start)
    name: str = "program"  # XLA's module is jit_<name>, as `jax.jit` of the function would name it
    donate: bool = False  # every argument's buffers given to the result
    compiler_options: dict | None = None

    def out_shapes(self) -> Any:
        """The result's pytree of `jax.ShapeDtypeStruct`s."""
        leaves = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in self.exported.out_avals]
        return jax.tree.unflatten(self.out_tree, leaves)

    def compile(self) -> Callable[..., Any]:
        """The compiled program (from the persistent cache where it is there),
        called with the same pytrees as the traced function."""
        program = _named_jit(self.exported.call, self.name, len(self.exported.in_avals), self.donate,
                             self.compiler_options).lower(*self.exported.in_avals).compile()
        in_tree, out_tree = self.in_tree, self.out_tree

        def call(*args: Any) -> Any:
            return jax.tree.unflatten(out_tree, program(*in_tree.flatten_up_to(args)))

        return call


def trace(fn: Callable[..., Any], args: tuple, *, name: str, key: str | None = None, folder: str | None = None,
          donate: bool = False, compiler_options: dict | None = None) -> Traced | _Jitted:
    """`fn(*args)` (arrays or `jax.ShapeDtypeStruct`s) traced and exported,
    or loaded from `folder`/armjax-programs where a start with the same
    `key` stored it; stored there when traced. `key` must name everything
    the trace reads besides `code_fingerprint()` and the arguments' shapes
    (settings, model files); None stores nothing. A program `jax.export`
    refuses is one warning and lowered by `jax.jit` instead."""
    path = _path(folder, key, name)
    options = {"name": name, "donate": donate, "compiler_options": compiler_options}
    loaded = _load(path, args)
    if loaded is not None:
        return dataclasses.replace(loaded, **options)
    leaves, in_tree = jax.tree.flatten(args)
    trees = {}

    def flat(*xs: Any) -> list:
        out, trees["out"] = jax.tree.flatten(fn(*jax.tree.unflatten(in_tree, xs)))
        return out

    flat.__name__ = name
    shapes = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves]
    try:
        exported = export.export(jax.jit(flat))(*shapes)
    except (NotImplementedError, ValueError) as e:
        # export's refusals: a host callback, a custom call without a stable
        # ABI; any other error (a bug in the traced code) is raised as it is
        if not _REFUSED.search(str(e)):
            raise
        first = str(e).strip().splitlines()[0]
        print(f"warning: program {name} cannot be kept ({first}); it is traced on every start", file=sys.stderr)
        return jitted(fn, args, **options)
    traced = Traced(exported, in_tree, trees["out"], **options)
    _store(path, traced)
    return traced


@dataclasses.dataclass(frozen=True)
class _Jitted:
    """A program that `jax.export` refused, lowered by `jax.jit` (`Traced`'s calls)."""

    lowered: Any  # jax.stages.Lowered

    def out_shapes(self) -> Any:
        return self.lowered.out_info

    def compile(self) -> Callable[..., Any]:
        return self.lowered.compile()


def jitted(fn: Callable[..., Any], args: tuple, *, name: str, donate: bool = False,
           compiler_options: dict | None = None) -> _Jitted:
    """`fn(*args)` lowered by `jax.jit`, nothing exported or kept: `trace`'s
    fallback, with the same calls (`.compile()`, `.out_shapes()`)."""
    return _Jitted(_named_jit(fn, name, len(args), donate, compiler_options).lower(*args))


def _named_jit(fn: Callable[..., Any], name: str, n_args: int, donate: bool, compiler_options: dict | None) -> Any:
    """`jax.jit` of `fn` under `name` (XLA's module jit_<name>), every argument donated where `donate`."""
    def program(*xs: Any) -> Any:
        return fn(*xs)

    program.__name__ = name
    return jax.jit(program, donate_argnums=tuple(range(n_args)) if donate else (), compiler_options=compiler_options)


def code_fingerprint() -> str:
    """A digest of what every trace reads besides its settings: armjax's
    source, the library versions, the trace-time JAX flags and the backend."""
    h = hashlib.sha256(_sources())
    h.update(repr([sys.version, _versions(), [getattr(jax.config, f) for f in _TRACE_FLAGS],
                   jax.default_backend()]).encode())
    return h.hexdigest()


@functools.cache
def _sources() -> bytes:
    """armjax's source files, digested once per process."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.digest()


@functools.cache
def _versions() -> tuple[str | None, ...]:
    """The libraries' versions, read once per process (each start reads them per program)."""
    out = []
    for name in _LIBRARIES:
        try:
            out.append(importlib.metadata.version(name))
        except importlib.metadata.PackageNotFoundError:
            out.append(None)
    return tuple(out)


def _path(folder: str | None, key: str | None, name: str) -> Path | None:
    if not folder or key is None:
        return None
    digest = hashlib.sha256((code_fingerprint() + key).encode()).hexdigest()[:32]
    return Path(os.path.expanduser(folder)) / PROGRAMS / digest / f"{name}.bin"


def _load(path: Path | None, args: tuple) -> Traced | None:
    """The stored program, or None where there is none, it cannot be read
    or it takes other arguments (a torn or foreign file is traced again and
    written over)."""
    if path is None or not path.is_file():
        return None
    try:
        record = pickle.loads(path.read_bytes())
        traced = Traced(export.deserialize(bytearray(record["exported"])), record["in_tree"], record["out_tree"])
    except Exception:  # noqa: BLE001  any unreadable file means the same: trace again
        return None
    leaves, tree = jax.tree.flatten(args)
    given = [(tuple(x.shape), x.dtype) for x in leaves]
    if tree != traced.in_tree or given != [(tuple(a.shape), a.dtype) for a in traced.exported.in_avals]:
        return None
    return traced


def _store(path: Path | None, traced: Traced) -> None:
    """Written whole or not at all; a folder that refuses it (full, read-only)
    costs the next start its tracing, so it is a warning, not a failure."""
    if path is None:
        return
    record = {"exported": bytes(traced.exported.serialize()), "in_tree": traced.in_tree, "out_tree": traced.out_tree}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, pickle.dumps(record))
    except OSError as e:
        print(f"warning: {path}: {e.strerror or e}; the program is not kept (the next start traces it again)",
              file=sys.stderr)
