"""What the commands that read a run directory share."""

from __future__ import annotations

from pathlib import Path

from armjax.artifacts import Run, load_run, read_config
from armjax.compile_cache import enable_compile_cache


def load(run_dir: Path) -> Run:
    """The run, with the compile cache it was trained with switched on first
    (the cache must be set before JAX's first compile): a `physics=chain`
    run's evaluation programs then compile once across commands."""
    enable_compile_cache(read_config(run_dir).compile_cache)
    return load_run(run_dir)
