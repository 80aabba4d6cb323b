"""Discrete motion primitives (action shaping): one categorical over a few moves.

* `joint_steps`: each joint ± one step, plus hold (2·nu + 1 actions).
* `cartesian_steps`: end-effector ±x/±y/±z, plus hold (7 actions), turned
  into joint increments by damped least squares on the end-effector Jacobian.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from armjax.spaces import distributions as D
from armjax.spaces.base import ActionSpace, Params


def cartesian_to_joint(env: Any, qpos: jax.Array, dx: jax.Array, damping: float,
                       free: jax.Array | None = None) -> jax.Array:
    """Joint commands (N, nu) in [−1, 1] that move the end effector by `dx` (N, 3) metres.

    dq = Jᵀ(JJᵀ + λ²I)⁻¹ dx (damped least squares, well-behaved near
    singularities), in env units (1 = the joint's largest step). If any joint
    would exceed its step, the whole vector is scaled down so the direction
    of the Cartesian motion is kept rather than distorted by clipping.
    `free` (N, nu): the joints the solve may move (the others' columns of J
    are zero); None: all.
    """
    jac = jax.vmap(env.chain.ee_jacobian)(qpos)[..., : env.action_size]  # (N, 3, nu)
    if free is not None:
        jac = jac * free[..., None, :]
    jjt = jac @ jnp.swapaxes(jac, -1, -2) + (damping**2) * jnp.eye(3, dtype=jac.dtype)
    y = jnp.linalg.solve(jjt, dx[..., None])
    dq = (jnp.swapaxes(jac, -1, -2) @ y)[..., 0]
    cmd = dq / env.step_size
    peak = jnp.max(jnp.abs(cmd), axis=-1, keepdims=True)
    return cmd / jnp.maximum(peak, 1.0)


def _command_pose(env_state: Any) -> jax.Array:
    # increments are added to the position target, so linearize around it
    # (the arm lags the target by a step or two while moving)
    p = env_state.physics
    return p.qpos.at[..., : p.ctrl.shape[-1]].set(p.ctrl)


class CategoricalHead(nn.Module):
    num_actions: int

    @nn.compact
    def __call__(self, features: jax.Array) -> Params:
        logits = nn.Dense(self.num_actions, kernel_init=nn.initializers.orthogonal(0.01))(features)
        return {"logits": logits}


class _Categorical(ActionSpace):
    num_heads = 1
    num_actions: int

    def head(self) -> nn.Module:
        return CategoricalHead(self.num_actions)

    def sample(self, params: Params, key: jax.Array) -> jax.Array:
        return D.categorical_sample(key, params["logits"], params.get("mask"))

    def log_prob(self, params: Params, action: jax.Array) -> jax.Array:
        return D.categorical_log_prob(params["logits"], action, params.get("mask"))[..., None]

    def entropy(self, params: Params) -> jax.Array:
        return D.categorical_entropy(params["logits"], params.get("mask"))[..., None]

    def mode(self, params: Params) -> jax.Array:
        return D.categorical_mode(params["logits"], params.get("mask"))


class JointSteps(_Categorical):
    """Action 2j (+) / 2j+1 (−) moves joint j by `step` (env units); the last one holds."""

    name = "joint_steps"

    def __init__(self, action_size: int, step: float = 1.0):
        if not 0.0 < step <= 1.0:
            raise ValueError(f"joint_steps step={step}: must be in (0, 1] (fraction of the joint's max step)")
        self.action_size = action_size
        self.step = step
        self.num_actions = 2 * action_size + 1
        table = jnp.zeros((self.num_actions, action_size))
        j = jnp.arange(action_size)
        table = table.at[2 * j, j].set(step).at[2 * j + 1, j].set(-step)
        self.table = table  # (num_actions, nu); last row: hold

    def decode(self, action: jax.Array, env: Any, env_state: Any) -> jax.Array:
        return self.table[action]


class CartesianSteps(_Categorical):
    """Actions +x, −x, +y, −y, +z, −z move the end effector by `step` metres; 6 holds."""

    name = "cartesian_steps"

    def __init__(self, step: float = 0.015, damping: float = 0.05):
        if step <= 0.0 or damping < 0.0:
            raise ValueError(f"cartesian_steps needs step > 0 and damping >= 0, got {step}, {damping}")
        self.step = step
        self.damping = damping
        self.num_actions = 7
        eye = jnp.eye(3)
        self.table = jnp.concatenate(
            [jnp.stack([eye, -eye], axis=1).reshape(6, 3), jnp.zeros((1, 3))]
        ) * step  # (7, 3) displacements

    def decode(self, action: jax.Array, env: Any, env_state: Any) -> jax.Array:
        dx = self.table[action]
        return cartesian_to_joint(env, _command_pose(env_state), dx, self.damping)
