"""`cartesian_continuous`: the policy commands an end-effector displacement.

A Gaussian over (dx, dy, dz) in [-1, 1]³ × `step` metres per control step;
damped least squares on the arm's Jacobian turns it into joint increments
(`discrete.cartesian_to_joint`), with the joints already at a limit in the
direction they would move masked out of the solve, so the others make the
motion instead of a clipped joint losing it. The learner sets where the hand
goes, a low-level controller gets it there (the lecture's assisted mode);
the action has three entries on every arm, so one recipe serves them all.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from armjax.spaces.continuous import Continuous
from armjax.spaces.discrete import _command_pose, cartesian_to_joint

# rad: a joint target this close to its limit counts as at the limit
AT_LIMIT = 1e-4


def limited_cartesian_to_joint(env: Any, qpos: jax.Array, dx: jax.Array, damping: float) -> jax.Array:
    """`cartesian_to_joint`, solved again without the joints the first solve
    pushes past a limit their target already sits at."""
    cmd = cartesian_to_joint(env, qpos, dx, damping)
    q = qpos[..., : env.action_size]
    stuck = ((q >= env.joint_high - AT_LIMIT) & (cmd > 0)) | ((q <= env.joint_low + AT_LIMIT) & (cmd < 0))
    return cartesian_to_joint(env, qpos, dx, damping, free=(~stuck).astype(qpos.dtype))


class CartesianContinuous(Continuous):
    """Gaussian end-effector displacements, `step` metres per unit, per control step."""

    def __init__(self, step: float = 0.03, damping: float = 0.05, init_log_std: float = 0.0,
                 state_std: bool = False):
        if step <= 0.0 or damping < 0.0:
            raise ValueError(f"cartesian_continuous needs step > 0 and damping >= 0, got {step}, {damping}")
        super().__init__(3, init_log_std=init_log_std, state_std=state_std)
        self.name = "cartesian_continuous"
        self.step, self.damping = step, damping

    def decode(self, action: jax.Array, env: Any, env_state: Any) -> jax.Array:
        dx = jnp.clip(action, -1.0, 1.0) * self.step
        return limited_cartesian_to_joint(env, _command_pose(env_state), dx, self.damping)
