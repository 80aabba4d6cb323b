"""Hybrid (parameterized) actions: a discrete type with type-specific continuous arguments.

Types: 0 `joint_move` (nu joint increments), 1 `cartesian_move` (3-D
end-effector displacement, mapped to joints by damped least squares like
`cartesian_steps`), 2 `hold` (no arguments). An action is the pytree
`{"type": (...) int, "args": (..., nu + 3)}`: the joint arguments first, then
the Cartesian ones; a type reads only its own slice.

Every variant's head returns the argument Gaussian for each type,
`mean`/`log_std` of shape (..., 3, nu + 3), so one distribution serves all:

* `h_ppo`: one argument head over the shared features, independent of the
  type (all rows equal);
* `autoregressive`: the argument MLP also sees one-hot(type). The head
  evaluates it for every type (there are three), and `sample` draws the type
  first and then the arguments from that type's row, which is sequential
  sampling without needing the network inside `sample`; `log_prob` reads the
  row of the stored type, i.e. recomputes the arguments' distribution
  conditioned on it;
* `separate_heads`: one argument MLP per type (joint_move's and
  cartesian_move's), the chosen type selects it.

Heads for PPO: [type, arguments]. log p(arguments | type) sums only the
dimensions the type uses. The entropy is the exact chain rule
H(type) + Σ_k p(k)·H(arguments_k | k), split the same way.
"""

from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from armjax.spaces import distributions as D
from armjax.spaces.base import ActionSpace, Params
from armjax.spaces.discrete import _command_pose, cartesian_to_joint
from armjax.spaces.multi_discrete import StackedMLP

TYPES = ("joint_move", "cartesian_move", "hold")
VARIANTS = ("h_ppo", "autoregressive", "separate_heads")
_SMALL = nn.initializers.orthogonal(0.01)


def uses_table(nu: int) -> jax.Array:
    """(types, nu + 3) booleans: which argument dimensions each type reads."""
    joint = jnp.arange(nu + 3) < nu
    return jnp.stack([joint, ~joint, jnp.zeros(nu + 3, bool)])


class HybridHead(nn.Module):
    variant: str
    nu: int
    hidden: Sequence[int]
    init_log_std: float = 0.0

    @nn.compact
    def __call__(self, features: jax.Array) -> Params:
        n_types, n_args = len(TYPES), self.nu + 3
        lead = features.shape[:-1]
        type_logits = nn.Dense(n_types, kernel_init=_SMALL, name="type")(features)
        if self.variant == "h_ppo":
            mean = nn.Dense(n_args, kernel_init=_SMALL, name="args")(features)
            mean = jnp.broadcast_to(mean[..., None, :], lead + (n_types, n_args))
        elif self.variant == "autoregressive":
            onehot = jnp.broadcast_to(jnp.eye(n_types), lead + (n_types, n_types))
            x = jnp.concatenate(
                [jnp.broadcast_to(features[..., None, :], lead + (n_types, features.shape[-1])), onehot], -1
            )
            for i, width in enumerate(self.hidden):
                x = nn.tanh(nn.Dense(width, name=f"args_hidden{i}")(x))
            mean = nn.Dense(n_args, kernel_init=_SMALL, name="args")(x)
        elif self.variant == "separate_heads":
            # only the two types with arguments get a head; hold's row is unused
            x = jnp.broadcast_to(features[..., None, :], lead + (2, features.shape[-1]))
            per_type = StackedMLP(2, self.hidden, n_args, name="args")(x)
            mean = jnp.concatenate([per_type, jnp.zeros(lead + (1, n_args))], axis=-2)
        else:
            raise ValueError(f"unknown hybrid variant {self.variant!r}; choose one of {VARIANTS}")
        log_std = self.param(
            "log_std", nn.initializers.constant(self.init_log_std), (n_types, n_args)
        )
        return {
            "type_logits": type_logits,
            "mean": mean,
            "log_std": jnp.broadcast_to(log_std, mean.shape),
        }


class Hybrid(ActionSpace):
    num_heads = 2

    def __init__(
        self,
        variant: str,
        action_size: int,
        cartesian_step: float = 0.03,
        damping: float = 0.05,
        hidden: Sequence[int] = (32,),
        init_log_std: float = 0.0,
    ):
        if variant not in VARIANTS:
            raise ValueError(f"unknown hybrid variant {variant!r}; choose one of {VARIANTS}")
        if cartesian_step <= 0.0 or damping < 0.0:
            raise ValueError(f"{variant}: need cartesian_step > 0 and damping >= 0")
        self.name = variant
        self.action_size = action_size
        self.cartesian_step = cartesian_step
        self.damping = damping
        self.hidden = tuple(hidden)
        self.init_log_std = init_log_std
        self.uses = uses_table(action_size)

    def head(self) -> nn.Module:
        return HybridHead(self.name, self.action_size, self.hidden, self.init_log_std)

    def sample(self, params: Params, key: jax.Array) -> dict[str, jax.Array]:
        return D.hybrid_sample(key, params["type_logits"], params["mean"], params["log_std"])

    def log_prob(self, params: Params, action: dict[str, jax.Array]) -> jax.Array:
        return D.hybrid_log_prob(params["type_logits"], params["mean"], params["log_std"], self.uses, action)

    def entropy(self, params: Params) -> jax.Array:
        return D.hybrid_entropy(params["type_logits"], params["log_std"], self.uses)

    def mode(self, params: Params) -> dict[str, jax.Array]:
        return D.hybrid_mode(params["type_logits"], params["mean"])

    def decode(self, action: dict[str, jax.Array], env: Any, env_state: Any) -> jax.Array:
        """joint_move: clip(args[:nu]); cartesian_move: DLS of clip(args[nu:])·step; hold: 0."""
        nu = self.action_size
        args = jnp.clip(action["args"], -1.0, 1.0)
        joint = args[..., :nu]
        dx = args[..., nu:] * self.cartesian_step
        cart = cartesian_to_joint(env, _command_pose(env_state), dx, self.damping)
        kind = action["type"][..., None]
        return jnp.where(kind == 0, joint, jnp.where(kind == 1, cart, 0.0))
