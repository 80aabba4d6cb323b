"""The interface every physics backend implements.

A backend advances a batch of arms by one control step. Its only state is the
integration state that the environment carries (joint positions, velocities and
position targets), so a step is a pure function: XLA may batch, reorder or
repeat it, `vmap` composes, and a checkpoint of the environment state is a
checkpoint of the physics.
"""

from __future__ import annotations

import copy
from typing import Protocol

import jax
import mujoco
import numpy as np


class Physics(Protocol):
    """Advances one arm by one control step; `vmap` it for a batch."""

    name: str
    model: mujoco.MjModel
    n_substeps: int
    # steps by calling back into the host (MuJoCo C): its programs hold a
    # pointer to this process's Python and cannot be exported and stored
    host_calls: bool

    def step(
        self,
        qpos: jax.Array,
        qvel: jax.Array,
        ctrl: jax.Array,
        model_fields: dict[str, jax.Array] | None = None,
    ) -> tuple[jax.Array, jax.Array]:
        """(nq,), (nv,), (nu,) → next (qpos, qvel) after `n_substeps` steps.

        `model_fields`: MjModel field name → this arm's value (domain
        randomization), e.g. {"body_mass": (nbody,)}; the model's own values
        where absent. See `MODEL_FIELDS`.

        A diverged simulation returns non-finite values; the environment
        detects and resets it.
        """
        ...


# the model fields a step may override per arm
MODEL_FIELDS = (
    "body_mass",
    "body_inertia",
    "dof_damping",
    "dof_armature",
    "actuator_gainprm",
    "actuator_biasprm",
)


def check_fields(model_fields: dict | None) -> dict:
    fields = dict(model_fields or {})
    bad = sorted(set(fields) - set(MODEL_FIELDS))
    if bad:
        raise ValueError(f"model field(s) {bad} cannot be set per arm; valid: {', '.join(MODEL_FIELDS)}")
    return fields


def prepare_model(
    model: mujoco.MjModel, *, constraints: bool = False
) -> mujoco.MjModel:
    """A copy of `model` with the options both backends must share.

    Contacts are always off: collisions are computed analytically by the task.
    The constraint solver (joint limits) is off by default because the action
    decoder clips targets to the limits and the stiff servos track them, so it
    would only cost time. Warm-starting is off so a step depends on nothing
    but (qpos, qvel, ctrl), and MuJoCo's own auto-reset on divergence is off
    so the environment sees, counts and resets a diverged simulation itself.
    """
    model = copy.deepcopy(model)
    flags = mujoco.mjtDisableBit
    model.opt.disableflags |= flags.mjDSBL_CONTACT | flags.mjDSBL_WARMSTART
    model.opt.disableflags |= flags.mjDSBL_AUTORESET
    if not constraints:
        model.opt.disableflags |= flags.mjDSBL_CONSTRAINT
    return model



def substeps(model: mujoco.MjModel, ctrl_dt: float) -> int:
    """Number of simulation steps per control period; it must divide evenly."""
    n = ctrl_dt / model.opt.timestep
    if n < 1 or abs(n - round(n)) > 1e-6:
        raise ValueError(
            f"ctrl_dt={ctrl_dt} is not a whole multiple of the simulation "
            f"timestep {model.opt.timestep}"
        )
    return int(round(n))


def as_f32(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float32)
