"""MuJoCo XLA (`mujoco.mjx`, impl="jax"): the GPU backend."""

from __future__ import annotations

import contextlib
import io
import sys

import jax
import jax.numpy as jnp
import mujoco

# MJX print()s the import failure of its optional Warp backend, which the
# impl="jax" path never uses: those lines are dropped, anything else goes to
# stderr (stdout belongs to the programs: the evaluation CLIs print JSON there)
_WARP_NOTICES = ("Failed to import warp", "Failed to import mujoco_warp")
with contextlib.redirect_stdout(io.StringIO()) as _printed:
    from mujoco import mjx
for _line in _printed.getvalue().splitlines():
    if not _line.startswith(_WARP_NOTICES):
        print(_line, file=sys.stderr)

from armjax.physics.base import check_fields


class MjxPhysics:
    """Physics backend `mjx`: the same model compiled into the JAX program."""

    name = "mjx"
    host_calls = False

    def __init__(self, model: mujoco.MjModel, n_substeps: int):
        self.model = model
        self.n_substeps = n_substeps
        self.mjx_model = mjx.put_model(model, impl="jax")
        self._data = mjx.make_data(self.mjx_model)

    def step(
        self,
        qpos: jax.Array,
        qvel: jax.Array,
        ctrl: jax.Array,
        model_fields: dict[str, jax.Array] | None = None,
    ) -> tuple[jax.Array, jax.Array]:
        # Start each control step from a fresh Data holding only the
        # integration state, exactly as the C backend does.
        data = self._data.replace(qpos=qpos, qvel=qvel, ctrl=ctrl)
        model = self.mjx_model
        fields = check_fields(model_fields)
        if fields:
            # under vmap these are per-arm values: a batched mjx.Model
            model = model.replace(
                **{k: jnp.asarray(v, getattr(model, k).dtype) for k, v in fields.items()}
            )

        def substep(d, _):
            return mjx.step(model, d), None

        data, _ = jax.lax.scan(substep, data, None, length=self.n_substeps)
        return data.qpos.astype(jnp.float32), data.qvel.astype(jnp.float32)
