"""MuJoCo XLA (`mujoco.mjx`, impl="jax"): the GPU backend."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx


class MjxPhysics:
    """Physics backend `mjx`: the same model compiled into the JAX program."""

    name = "mjx"

    def __init__(self, model: mujoco.MjModel, n_substeps: int):
        self.model = model
        self.n_substeps = n_substeps
        self.mjx_model = mjx.put_model(model, impl="jax")
        self._data = mjx.make_data(self.mjx_model)

    def step(
        self, qpos: jax.Array, qvel: jax.Array, ctrl: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        # Start each control step from a fresh Data holding only the
        # integration state, exactly as the C backend does.
        data = self._data.replace(qpos=qpos, qvel=qvel, ctrl=ctrl)

        def substep(d, _):
            return mjx.step(self.mjx_model, d), None

        data, _ = jax.lax.scan(substep, data, None, length=self.n_substeps)
        return data.qpos.astype(jnp.float32), data.qvel.astype(jnp.float32)
