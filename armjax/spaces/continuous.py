"""Continuous joint increments: a diagonal Gaussian, log σ a parameter or a function of the state."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from armjax.spaces import distributions as D
from armjax.spaces.base import ActionSpace, Params


# bounds of a state-dependent log σ: the head's output is unbounded
LOG_STD_RANGE = (-7.0, 2.0)


class GaussianHead(nn.Module):
    action_size: int
    init_log_std: float = 0.0
    # log σ = the parameter + a linear function of the trunk features (zero at
    # initialisation): a policy that must hold still at the goal can go quiet
    # there and keep exploring elsewhere
    state_std: bool = False

    @nn.compact
    def __call__(self, features: jax.Array) -> Params:
        mean = nn.Dense(self.action_size, kernel_init=nn.initializers.orthogonal(0.01))(features)
        log_std = self.param(
            "log_std", nn.initializers.constant(self.init_log_std), (self.action_size,)
        )
        if self.state_std:
            shift = nn.Dense(self.action_size, kernel_init=nn.initializers.zeros, name="log_std_state")(features)
            return {"mean": mean, "log_std": jnp.clip(log_std + shift, *LOG_STD_RANGE)}
        return {"mean": mean, "log_std": jnp.broadcast_to(log_std, mean.shape)}


SQUASHES = ("clip", "tanh")


class Continuous(ActionSpace):
    """Gaussian joint increments, mapped into [-1, 1] by clipping or tanh squashing.

    `squash="clip"`: actions are stored unclipped and clipped when applied (the
    density ignores the clipping). `squash="tanh"`: actions are a = tanh(u),
    stored squashed, with the change-of-variables log-det in the density; the
    mode is tanh(mean).
    """

    def __init__(self, action_size: int, init_log_std: float = 0.0, squash: str = "clip",
                 state_std: bool = False):
        if squash not in SQUASHES:
            raise ValueError(f"squash={squash!r}; choose one of {SQUASHES}")
        self.action_size = action_size
        self.init_log_std = init_log_std
        self.state_std = state_std
        self.squash = squash
        self.name = "continuous" if squash == "clip" else "continuous_tanh"

    def head(self) -> nn.Module:
        return GaussianHead(self.action_size, self.init_log_std, self.state_std)

    def sample(self, params: Params, key: jax.Array) -> jax.Array:
        if self.squash == "tanh":
            return D.tanh_gaussian_sample(key, params["mean"], params["log_std"])
        return D.gaussian_sample(key, params["mean"], params["log_std"])

    def log_prob(self, params: Params, action: jax.Array) -> jax.Array:
        if self.squash == "tanh":
            per_dim = D.tanh_gaussian_log_prob(params["mean"], params["log_std"], action)
        else:
            per_dim = D.gaussian_log_prob(params["mean"], params["log_std"], action)
        return per_dim.sum(-1, keepdims=True)

    def entropy(self, params: Params) -> jax.Array:
        if self.squash == "tanh":
            per_dim = D.tanh_gaussian_entropy(params["mean"], params["log_std"])
        else:
            per_dim = D.gaussian_entropy(params["log_std"])
        return per_dim.sum(-1, keepdims=True)

    def mode(self, params: Params) -> jax.Array:
        if self.squash == "tanh":
            return D.tanh_gaussian_mode(params["mean"])
        return params["mean"]

    def decode(self, action: jax.Array, env, env_state) -> jax.Array:
        return jnp.clip(action, -1.0, 1.0)
