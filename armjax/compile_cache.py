"""JAX's persistent compilation cache, switched on for a folder.

Training (`armjax.runner`), the commands that read a run directory and the
benchmarks call `enable_compile_cache` before JAX's first compile, so that a
second start loads its programs instead of compiling them again.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["enable_compile_cache"]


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
