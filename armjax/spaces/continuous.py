"""Continuous joint increments: a diagonal Gaussian with state-independent log σ."""

from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp

from armjax.spaces.base import ActionSpace, Params

_LOG_2PI = math.log(2.0 * math.pi)


class GaussianHead(nn.Module):
    action_size: int
    init_log_std: float = 0.0

    @nn.compact
    def __call__(self, features: jax.Array) -> Params:
        mean = nn.Dense(self.action_size, kernel_init=nn.initializers.orthogonal(0.01))(features)
        log_std = self.param(
            "log_std", nn.initializers.constant(self.init_log_std), (self.action_size,)
        )
        return {"mean": mean, "log_std": jnp.broadcast_to(log_std, mean.shape)}


class Continuous(ActionSpace):
    """Gaussian actions, stored unclipped and clipped to [-1, 1] when applied."""

    name = "continuous"

    def __init__(self, action_size: int, init_log_std: float = 0.0):
        self.action_size = action_size
        self.init_log_std = init_log_std

    def head(self) -> nn.Module:
        return GaussianHead(self.action_size, self.init_log_std)

    def sample(self, params: Params, key: jax.Array) -> jax.Array:
        noise = jax.random.normal(key, params["mean"].shape)
        return params["mean"] + jnp.exp(params["log_std"]) * noise

    def log_prob(self, params: Params, action: jax.Array) -> jax.Array:
        z = (action - params["mean"]) * jnp.exp(-params["log_std"])
        per_dim = -0.5 * z * z - params["log_std"] - 0.5 * _LOG_2PI
        return per_dim.sum(-1, keepdims=True)

    def entropy(self, params: Params) -> jax.Array:
        per_dim = params["log_std"] + 0.5 * (1.0 + _LOG_2PI)
        return per_dim.sum(-1, keepdims=True)

    def mode(self, params: Params) -> jax.Array:
        return params["mean"]

    def decode(self, action: jax.Array, env, env_state) -> jax.Array:
        return jnp.clip(action, -1.0, 1.0)
