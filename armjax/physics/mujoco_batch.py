"""MuJoCo C, stepped from inside compiled JAX code.

A host call (a primitive of its own, below; `jax.pure_callback` where this
JAX lacks the hook) hands the whole (vmapped) batch to the host in one call;
`mujoco.batch.Batch` then steps every simulation on all cores. The batch is
scratch space: each call writes the complete integration state in (the
solver's warm start zeroed) and reads it back out, so the callback is a pure
function of its inputs. Per-arm model fields (domain randomization) are
written the same way: every call writes every expanded field, so no call sees
what an earlier one left behind.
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
    host_calls = True

    def __init__(self, model: mujoco.MjModel, n_substeps: int, nthread: int = 0):
        self.model = model
        self.n_substeps = n_substeps
        self.nthread = nthread
        self._batches: dict[int, mj_batch.Batch] = {}
        # per batch: the model fields given per-simulation values so far
        self._expanded: dict[int, set[str]] = {}
        self._lock = threading.Lock()
        self._rows = _RowLayout(model)

    def batch(self, nsim: int) -> mj_batch.Batch:
        """The MuJoCo batch that steps `nsim` simulations at once (made on first use).

        Its state is scratch: every host call writes the whole integration
        state in, so stepping it directly (a raw-stepping baseline, say)
        leaves no trace in the environments.
        """
        b = self._batches.get(nsim)
        if b is None:
            b = mj_batch.Batch(self.model, nsim=nsim, nthread=self.nthread)
            self._batches[nsim] = b
            self._expanded[nsim] = set()
        return b

    def _step_host(self, names: tuple[str, ...], x: np.ndarray, *values: np.ndarray) -> np.ndarray:
        """(..., row width) packed state rows (see `_RowLayout`) → (..., nq+nv) next (qpos, qvel).

        Every pass over a batch's state rows after a step misses the cache on
        each row (the worker threads wrote them): at 1024 arms one extra
        strided write costs ~2 % of the step, so the rows go in as one copy
        and (qpos, qvel) come out as one.
        """
        m = self.model
        lead = x.shape[:-1]
        for k, v in zip(names, values):
            base = getattr(m, k).shape
            lead = np.broadcast_shapes(lead, v.shape[: v.ndim - len(base)])
        nsim = int(np.prod(lead, dtype=np.int64))
        rows = self._rows
        with self._lock:  # a Batch must not be driven from two threads at once
            b = self.batch(nsim)
            expanded = self._expanded[nsim]
            for k in expanded - set(names):
                b.expand(k)[:] = getattr(m, k)
            for k, v in zip(names, values):
                base = getattr(m, k).shape
                b.expand(k)[:] = np.broadcast_to(v, lead + base).reshape((nsim,) + base)
                expanded.add(k)
            rows.write(b.state, np.broadcast_to(x, lead + x.shape[-1:]).reshape(nsim, -1))
            b.step(nstep=self.n_substeps)
            out = b.state[:, rows.qpos : rows.qpos + m.nq + m.nv].astype(np.float32)
        return out.reshape(lead + (m.nq + m.nv,))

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
        fields = {k: np.asarray(v) for k, v in check_fields(model_fields).items()}
        names = tuple(sorted(fields))
        out = self._step_host(names, self._rows.pack(np, qpos, qvel, ctrl), *(fields[k] for k in names))
        return out[..., : self.model.nq], out[..., self.model.nq :]

    def step(
        self,
        qpos: jax.Array,
        qvel: jax.Array,
        ctrl: jax.Array,
        model_fields: dict[str, jax.Array] | None = None,
    ) -> tuple[jax.Array, jax.Array]:
        fields = check_fields(model_fields)
        names = tuple(sorted(fields))
        args = (self._rows.pack(jnp, qpos, qvel, ctrl), *(fields[k] for k in names))
        if _host_step_p is None:  # this JAX lacks the lowering hook: the public API
            out_type = jax.ShapeDtypeStruct(args[0].shape[:-1] + (self.model.nq + self.model.nv,), jnp.float32)
            # expand_dims: nested vmaps (seeds × envs) arrive as one host call
            # with all batch axes in front, which becomes one MuJoCo batch.
            out = jax.pure_callback(
                functools.partial(self._step_host, names), out_type, *args, vmap_method="expand_dims"
            )
        else:
            (out,) = _host_step_p.bind(*args, physics=self, names=names)
        return out[..., : self.model.nq], out[..., self.model.nq :]


class _RowLayout:
    """The part of a batch's state rows that a step writes, and how to pack it.

    A step sets time, qpos, qvel, the solver's warm start and ctrl (time and
    warm start zero, so a call depends on its inputs alone). In MuJoCo's state
    layout these five fields adjoin; then the packed array is that span of a
    row, written with one copy. Otherwise each field is copied on its own.
    """

    def __init__(self, model: mujoco.MjModel):
        probe = mj_batch.Batch(model, nsim=1, nthread=1)
        sizes = {"time": 1, "qpos": model.nq, "qvel": model.nv, "qacc_warmstart": model.nv, "ctrl": model.nu}
        cols = {k: _column(probe, k) for k in sizes}
        # (name, column, size) of each field, in state-row order
        self.fields = sorted(((k, cols[k], n) for k, n in sizes.items()), key=lambda f: f[1])
        self.contiguous = all(c + n == c2 for (_, c, n), (_, c2, _) in zip(self.fields, self.fields[1:]))
        self.qpos = cols["qpos"]
        # qpos and qvel adjoin in every MuJoCo state layout: one copy out
        assert cols["qvel"] == cols["qpos"] + model.nq, cols

    def pack(self, xp, qpos, qvel, ctrl):
        """(qpos, qvel, ctrl) as float32 state rows (leading axes broadcast)."""
        lead = np.broadcast_shapes(qpos.shape[:-1], qvel.shape[:-1], ctrl.shape[:-1])
        given = {"qpos": qpos, "qvel": qvel, "ctrl": ctrl}
        parts = [
            xp.broadcast_to(xp.asarray(given[k], dtype=xp.float32), lead + (n,))
            if k in given else xp.zeros(lead + (n,), xp.float32)
            for k, _, n in self.fields
        ]
        return xp.concatenate(parts, axis=-1)

    def write(self, state: np.ndarray, x: np.ndarray) -> None:
        if self.contiguous:
            start = self.fields[0][1]
            state[:, start : start + x.shape[-1]] = x
            return
        offset = 0
        for _, col, n in self.fields:
            state[:, col : col + n] = x[:, offset : offset + n]
            offset += n


def _column(b: mj_batch.Batch, name: str) -> int:
    """Where a state field's bound view starts within a state row."""
    view = b.bind(name)
    return (view.__array_interface__["data"][0] - b.state.__array_interface__["data"][0]) // b.state.itemsize


# --- the host call as a primitive of its own ---------------------------------
# `jax.pure_callback` device_puts every operand before calling back, which on
# the CPU costs as much per control step as the physics of ~40 arms. This
# primitive hands the host function XLA's buffers as NumPy arrays directly.
# It batches like pure_callback's vmap_method="expand_dims": every batch axis
# is moved to the front, so nested vmaps reach the host as one MuJoCo batch.


def _abstract_eval(x, *fields, physics: MujocoBatchPhysics, names: tuple[str, ...]):
    m = physics.model
    lead = x.shape[:-1]
    for aval, k in zip(fields, names):
        base = getattr(m, k).shape
        lead = np.broadcast_shapes(lead, aval.shape[: aval.ndim - len(base)])
    # `update` keeps the operand's other type facets: under shard_map, the
    # mesh axes it varies over (the fields vary with the same environments)
    return (x.update(shape=lead + (m.nq + m.nv,), dtype=jnp.dtype(jnp.float32), weak_type=False),)


def _lowering(ctx, *operands, physics: MujocoBatchPhysics, names: tuple[str, ...]):
    results, _, _ = _emit_python_callback(
        ctx, lambda *args: (physics._step_host(names, *args),), None, list(operands), ctx.avals_in, ctx.avals_out,
        has_side_effect=False, returns_token=False,
    )
    return results


def _batch(args, dims, *, physics: MujocoBatchPhysics, names: tuple[str, ...]):
    args = [jnp.expand_dims(x, 0) if d is None else jnp.moveaxis(x, d, 0) for x, d in zip(args, dims)]
    return _host_step_p.bind(*args, physics=physics, names=names), (0,)


try:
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
