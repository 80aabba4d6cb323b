"""Physics backends: `mujoco` (MuJoCo C batch), `mjx` (MuJoCo XLA), `chain`
(the arm's smooth dynamics written out in JAX), `auto`."""

from __future__ import annotations

import functools
import sys

import jax
import mujoco

from armjax.physics.base import Physics, prepare_model, substeps

BACKENDS = ("mujoco", "mjx", "chain", "auto")


def resolve(name: str, model: mujoco.MjModel | None = None) -> str:
    """`auto` → `chain` where it can simulate `model` (prepared; None: the
    shipped arms, which it can); else `mujoco` on the CPU and `mjx` on an
    accelerator. `chain` is the faster backend on both
    (benchmarks/results/choices.md)."""
    if name not in BACKENDS:
        raise ValueError(f"unknown physics backend {name!r}; choose one of {BACKENDS}")
    if name != "auto":
        return name
    fallback = "mujoco" if jax.default_backend() == "cpu" else "mjx"
    if model is None:
        return "chain"
    from armjax.physics.chain import supports

    return "chain" if supports(model) is None else fallback


def make(
    name: str,
    model: mujoco.MjModel,
    ctrl_dt: float,
    *,
    constraints: bool = False,
    nthread: int = 0,
) -> Physics:
    """Builds a backend over a copy of `model` prepared for learning."""
    model = prepare_model(model, constraints=constraints)
    name = resolve(name, model)
    n = substeps(model, ctrl_dt)
    if name == "mujoco":
        from armjax.physics.mujoco_batch import MujocoBatchPhysics

        return MujocoBatchPhysics(model, n, nthread=nthread)
    if name == "chain":
        from armjax.physics.chain import ChainPhysics

        return ChainPhysics(model, n)
    if jax.default_backend() == "cpu":
        _warn_mjx_on_cpu()
    from armjax.physics.mjx import MjxPhysics

    return MjxPhysics(model, n)


@functools.cache
def _warn_mjx_on_cpu() -> None:
    print("warning: physics=mjx on a CPU runs about 250x slower than physics=mujoco (MuJoCo C); "
          "MJX is for GPUs", file=sys.stderr)


__all__ = ["BACKENDS", "Physics", "make", "prepare_model", "resolve", "substeps"]
