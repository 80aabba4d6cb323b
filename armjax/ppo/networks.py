"""Actor–critic MLPs with orthogonal initialization."""

from __future__ import annotations

from typing import Any, Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "tanh": nn.tanh,
    "relu": nn.relu,
    "elu": nn.elu,
    "silu": nn.silu,
    "gelu": nn.gelu,
}


def activation(name: str) -> Callable[[jax.Array], jax.Array]:
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; choose one of {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[name]


class MLP(nn.Module):
    hidden: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = activation(self.activation)
        for width in self.hidden:
            x = act(nn.Dense(width, kernel_init=nn.initializers.orthogonal(jnp.sqrt(2.0)))(x))
        return x


class ActorCritic(nn.Module):
    """Policy head over an actor trunk, value head over a critic trunk.

    `shared=True` uses one trunk for both (fewer FLOPs, the seed recipe's
    256-128); separate trunks keep value gradients out of the policy.
    """

    policy_head: nn.Module
    hidden: Sequence[int] = (256, 128)
    activation: str = "tanh"
    shared: bool = False

    def setup(self):
        self.actor = MLP(self.hidden, self.activation)
        self.critic = self.actor if self.shared else MLP(self.hidden, self.activation)
        self.value_head = nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0))

    def __call__(self, obs: jax.Array) -> tuple[Any, jax.Array]:
        features = self.actor(obs)
        critic_features = features if self.shared else self.critic(obs)
        # heads that model per-joint policies (spaces.separate) declare
        # `wants_obs` to read the observation itself, not only the trunk features
        if getattr(self.policy_head, "wants_obs", False):
            dist = self.policy_head(features, obs)
        else:
            dist = self.policy_head(features)
        return dist, self.value_head(critic_features)[..., 0]

    def value(self, obs: jax.Array) -> jax.Array:
        return self.value_head(self.critic(obs))[..., 0]
