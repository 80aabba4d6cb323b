"""MuJoCo C, stepped from inside compiled JAX code.

`jax.pure_callback` hands the whole (vmapped) batch to the host in one call;
`mujoco.batch.Batch` then steps every simulation on all cores. The batch is
scratch space: each call writes the complete integration state in and reads it
back out, so the callback is a pure function of its inputs. Per-arm model
fields (domain randomization) are written the same way: every call writes
every expanded field, so no call sees what an earlier one left behind.
"""

from __future__ import annotations

import functools
import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import batch as mj_batch

from armjax.physics.base import check_fields


class MujocoBatchPhysics:
    """Physics backend `mujoco`: MuJoCo C batch through a host callback."""

    name = "mujoco"

    def __init__(self, model: mujoco.MjModel, n_substeps: int, nthread: int = 0):
        self.model = model
        self.n_substeps = n_substeps
        self.nthread = nthread
        self._batches: dict[int, mj_batch.Batch] = {}
        # per batch: the model fields given per-simulation values so far
        self._expanded: dict[int, set[str]] = {}
        self._lock = threading.Lock()

    def _batch(self, nsim: int) -> mj_batch.Batch:
        b = self._batches.get(nsim)
        if b is None:
            b = mj_batch.Batch(self.model, nsim=nsim, nthread=self.nthread)
            self._batches[nsim] = b
        return b

    def step_numpy(
        self,
        qpos: np.ndarray,
        qvel: np.ndarray,
        ctrl: np.ndarray,
        model_fields: dict[str, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Steps arrays of shape (..., nq), (..., nv), (..., nu) on the host.

        `model_fields`: name → (..., *field shape) per-simulation model values.
        """
        m = self.model
        fields = {k: np.asarray(v) for k, v in check_fields(model_fields).items()}
        shapes = [qpos.shape[:-1], qvel.shape[:-1], ctrl.shape[:-1]]
        for k, v in fields.items():
            base = getattr(m, k).shape
            shapes.append(v.shape[: v.ndim - len(base)])
        lead = np.broadcast_shapes(*shapes)
        nsim = int(np.prod(lead, dtype=np.int64))
        with self._lock:  # a Batch must not be driven from two threads at once
            b = self._batch(nsim)
            expanded = self._expanded.setdefault(nsim, set())
            for k in expanded - set(fields):
                b.expand(k)[:] = getattr(m, k)
            for k, v in fields.items():
                base = getattr(m, k).shape
                b.expand(k)[:] = np.broadcast_to(v, lead + base).reshape((nsim,) + base)
                expanded.add(k)
            b.bind("qpos")[:] = np.broadcast_to(qpos, lead + (m.nq,)).reshape(nsim, m.nq)
            b.bind("qvel")[:] = np.broadcast_to(qvel, lead + (m.nv,)).reshape(nsim, m.nv)
            b.bind("ctrl")[:] = np.broadcast_to(ctrl, lead + (m.nu,)).reshape(nsim, m.nu)
            b.bind("time")[:] = 0.0
            b.step(nstep=self.n_substeps)
            qpos_out = b.bind("qpos").astype(np.float32).reshape(lead + (m.nq,))
            qvel_out = b.bind("qvel").astype(np.float32).reshape(lead + (m.nv,))
        return qpos_out, qvel_out

    def _step_host(self, names: tuple[str, ...], qpos, qvel, ctrl, *values):
        return self.step_numpy(qpos, qvel, ctrl, dict(zip(names, values)))

    def step(
        self,
        qpos: jax.Array,
        qvel: jax.Array,
        ctrl: jax.Array,
        model_fields: dict[str, jax.Array] | None = None,
    ) -> tuple[jax.Array, jax.Array]:
        fields = check_fields(model_fields)
        names = tuple(sorted(fields))
        args = (qpos, qvel, ctrl, *(fields[k] for k in names))
        if _host_step_p is None:  # this JAX lacks the lowering hook: the public API
            out_type = (
                jax.ShapeDtypeStruct(qpos.shape, jnp.float32),
                jax.ShapeDtypeStruct(qvel.shape, jnp.float32),
            )
            # expand_dims: nested vmaps (seeds × envs) arrive as one host call
            # with all batch axes in front, which becomes one MuJoCo batch.
            return jax.pure_callback(
                functools.partial(self._step_host, names), out_type, *args, vmap_method="expand_dims"
            )
        return tuple(_host_step_p.bind(*args, physics=self, names=names))


# --- the host call as a primitive of its own ---------------------------------
# `jax.pure_callback` device_puts every operand before calling back, which on
# the CPU costs as much per control step as the physics of ~40 arms. This
# primitive hands the host function XLA's buffers as NumPy arrays directly.
# It batches like pure_callback's vmap_method="expand_dims": every batch axis
# is moved to the front, so nested vmaps reach the host as one MuJoCo batch.


def _abstract_eval(*avals, physics: MujocoBatchPhysics, names: tuple[str, ...]):
    m = physics.model
    lead = np.broadcast_shapes(*(a.shape[:-1] for a in avals[:3]))
    for aval, k in zip(avals[3:], names):
        base = getattr(m, k).shape
        lead = np.broadcast_shapes(lead, aval.shape[: aval.ndim - len(base)])
    return (ShapedArray(lead + (m.nq,), jnp.float32), ShapedArray(lead + (m.nv,), jnp.float32))


def _lowering(ctx, *operands, physics: MujocoBatchPhysics, names: tuple[str, ...]):
    results, _, _ = _emit_python_callback(
        ctx, functools.partial(physics._step_host, names), None, list(operands), ctx.avals_in, ctx.avals_out,
        has_side_effect=False, returns_token=False,
    )
    return results


def _batch(args, dims, *, physics: MujocoBatchPhysics, names: tuple[str, ...]):
    args = [jnp.expand_dims(x, 0) if d is None else jnp.moveaxis(x, d, 0) for x, d in zip(args, dims)]
    return _host_step_p.bind(*args, physics=physics, names=names), (0, 0)


try:
    from jax.core import ShapedArray
    from jax.extend.core import Primitive
    from jax.interpreters import batching, mlir
    from jax.interpreters.mlir import emit_python_callback as _emit_python_callback
except ImportError:  # pragma: no cover - depends on the JAX release
    _host_step_p = None
else:
    _host_step_p = Primitive("mujoco_batch_step")
    _host_step_p.multiple_results = True
    _host_step_p.def_abstract_eval(_abstract_eval)
    _host_step_p.def_impl(
        lambda *args, physics, names: jax.jit(
            lambda *a: _host_step_p.bind(*a, physics=physics, names=names)
        )(*args)
    )
    mlir.register_lowering(_host_step_p, _lowering)
    batching.primitive_batchers[_host_step_p] = _batch
