"""Threefry unrolled on the CPU.

JAX lowers the threefry hash behind `jax.random` to a 5-trip `while` loop on
the CPU (rolled, to keep compiles small) and unrolled on accelerators. XLA:CPU
runs every loop trip as separate small kernels, so each random draw inside the
compiled training loop (a reset's targets and start poses, the policy's
samples) pays ~20 kernel launches for a handful of arithmetic. The unrolled
form is the same arithmetic, so every random number is bitwise unchanged:
arm_reach, 1024 envs on the 2-core CPU, the time outside MuJoCo per control
step goes from ~1.0 to ~0.66 ms (`jax.profiler` trace), and the env loop's
compile gets shorter too.

This replaces a private lowering rule; on a JAX without it nothing changes.
"""

from __future__ import annotations


def unroll_on_cpu() -> bool:
    """Registers JAX's own unrolled threefry lowering for the CPU; True if done."""
    try:
        from jax._src.random import threefry2x32 as tf
    except ImportError:  # pragma: no cover - where it lived before JAX 0.10
        try:
            from jax._src import prng as tf
        except ImportError:
            return False
    rule = getattr(tf, "_threefry2x32_lowering_rule", None)
    prim = getattr(tf, "threefry2x32_p", None)
    if rule is None or prim is None:  # pragma: no cover
        return False
    from jax.interpreters import mlir

    mlir.register_lowering(prim, rule, platform="cpu")
    return True
