"""OmegaConf resolvers the shipped configs use; registered on import.

Kept free of JAX imports so that `train.py` can register them before Hydra
composes a config without paying for `import jax` at start-up.
"""

from __future__ import annotations

from typing import Any

from omegaconf import OmegaConf


def per_backend(backend: str, cpu_value: Any, accelerator_value: Any) -> Any:
    """`${armjax.per_backend:${physics.backend},A,B}`: A where the physics is
    MuJoCo C (the CPU path), B where it is MJX (`auto` on an accelerator).
    An unknown backend gives A; `armjax.config.build` then names it."""
    if backend == "auto":
        from armjax.physics import resolve  # imports JAX: only when it must decide

        backend = resolve(backend)
    return accelerator_value if backend == "mjx" else cpu_value


OmegaConf.register_new_resolver("armjax.per_backend", per_backend, replace=True)
