"""The action-space interface the PPO core is written against.

An action space bundles a policy head (Flax module from trunk features to
distribution parameters), the distribution's sample/log_prob/entropy/mode, and
a decoder from a sampled action to the environment's joint commands. The PPO
core never looks inside: it stores what `sample` returns and asks `log_prob`
about it later, so every family plugs into the same compiled loop.
"""

from __future__ import annotations

import abc
from typing import Any

import flax.linen as nn
import jax

Params = Any  # a pytree of distribution parameters, batched like the features


class ActionSpace(abc.ABC):
    name: str
    # log_prob and entropy return (..., num_heads): one entry per independent
    # factor, so PPO can form one ratio (their sum) or one per head
    num_heads: int = 1

    @abc.abstractmethod
    def head(self) -> nn.Module:
        """Module mapping features (..., F) to distribution parameters."""

    @abc.abstractmethod
    def sample(self, params: Params, key: jax.Array) -> jax.Array: ...

    @abc.abstractmethod
    def log_prob(self, params: Params, action: jax.Array) -> jax.Array: ...

    @abc.abstractmethod
    def entropy(self, params: Params) -> jax.Array: ...

    @abc.abstractmethod
    def mode(self, params: Params) -> jax.Array: ...

    @abc.abstractmethod
    def decode(self, action: jax.Array, env: Any, env_state: Any) -> jax.Array:
        """Sampled actions (N, ...) → joint-increment commands (N, nu) in [-1, 1]."""
