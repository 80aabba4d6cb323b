"""Multi-discrete joint increments: K evenly spaced bins in [−1, 1] per joint.

The four modeling methods of the classic comparison (encoder input / head
output / number of encoders / number of heads):

============================  =================  ==========  ========  =====
space                         encoder input      head output encoders  heads
============================  =================  ==========  ========  =====
`multi_discrete`              observation        K per joint 1 (trunk) nu
`flat_discrete`               observation        K^nu        1 (trunk) 1
`different_encoders`          trunk features     K per joint nu        nu
`separate`                    task + own joint   K           nu        nu
============================  =================  ==========  ========  =====

`different_encoders` stacks one small MLP per joint on the shared trunk's
features (the head interface hands it features, and keeping the trunk makes
it differ from `multi_discrete` only in the per-head encoders). `separate`
ignores the trunk: joint j's own MLP sees the task features obs[12:22]
(end effector, target, offset, distance) and joint j's angle, velocity and
previous action, so it needs the observation itself (`wants_obs`).
"""

from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from armjax.spaces import distributions as D
from armjax.spaces.base import ActionSpace, Params
from armjax.spaces.discrete import CategoricalHead

_SMALL = nn.initializers.orthogonal(0.01)
_HIDDEN = nn.initializers.orthogonal(np.sqrt(np.float32(2.0)))  # no device work at import

# what each joint's policy of `separate` sees: the task, by feature name in
# the env's `observation_layout`, and its own joint's features
TASK_FEATURES = ("ee", "target", "to_target", "distance")
JOINT_FEATURES = ("qpos", "qvel", "prev_action")


def bin_values(bins: int) -> jax.Array:
    return jnp.linspace(-1.0, 1.0, bins)


def check_bins(bins: int, name: str) -> None:
    if bins < 3 or bins % 2 == 0:
        raise ValueError(f"{name}: bins={bins} must be odd and >= 3 so that 0 is a choice")


class StackedDense(nn.Module):
    """H independent Dense layers applied in one einsum: (..., H, F) → (..., H, out)."""

    heads: int
    features: int
    kernel_init: Any = _HIDDEN

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        kernel_shape = (self.heads, x.shape[-1], self.features)
        kernel = self.param("kernel", self.kernel_init, kernel_shape)
        bias = self.param("bias", nn.initializers.zeros, (self.heads, self.features))
        return jnp.einsum("...hf,hfo->...ho", x, kernel) + bias


def _stacked_init(scale: float):
    base = nn.initializers.orthogonal(scale)

    def init(key, shape, dtype=jnp.float32):
        keys = jax.random.split(key, shape[0])
        return jnp.stack([base(k, shape[1:], dtype) for k in keys])

    return init


class StackedMLP(nn.Module):
    """One MLP per head, evaluated together; input (..., H, F), output (..., H, out)."""

    heads: int
    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.tanh(StackedDense(self.heads, width, _stacked_init(jnp.sqrt(2.0)))(x))
        return StackedDense(self.heads, self.out, _stacked_init(0.01))(x)


class MultiHead(nn.Module):
    """One Dense over the trunk features, reshaped to (..., nu, K)."""

    joints: int
    bins: int

    @nn.compact
    def __call__(self, features: jax.Array) -> Params:
        logits = nn.Dense(self.joints * self.bins, kernel_init=_SMALL)(features)
        return {"logits": logits.reshape(features.shape[:-1] + (self.joints, self.bins))}


class PerJointEncoderHead(nn.Module):
    joints: int
    bins: int
    hidden: Sequence[int]

    @nn.compact
    def __call__(self, features: jax.Array) -> Params:
        x = jnp.broadcast_to(features[..., None, :], features.shape[:-1] + (self.joints, features.shape[-1]))
        return {"logits": StackedMLP(self.joints, self.hidden, self.bins)(x)}


class SeparatePolicyHead(nn.Module):
    joints: int
    bins: int
    hidden: Sequence[int]
    task: tuple[int, ...]  # observation indices of the task features
    joint_start: tuple[int, ...]  # where each of JOINT_FEATURES starts
    # ActorCritic hands this head the (normalized) observation as well
    wants_obs: bool = True

    @nn.compact
    def __call__(self, features: jax.Array, obs: jax.Array) -> Params:
        task = obs[..., jnp.asarray(self.task)]
        per_joint = [
            jnp.concatenate([task] + [obs[..., s + j, None] for s in self.joint_start], axis=-1)
            for j in range(self.joints)
        ]
        x = jnp.stack(per_joint, axis=-2)  # (..., nu, 13)
        return {"logits": StackedMLP(self.joints, self.hidden, self.bins)(x)}


class MultiDiscrete(ActionSpace):
    """Actions (..., nu) of bin indices; one head (and one PPO ratio) per joint."""

    def __init__(self, name: str, action_size: int, bins: int = 5, hidden: Sequence[int] = (32,),
                 layout: dict[str, slice] | None = None):
        if name not in ("multi_discrete", "different_encoders", "separate"):
            raise ValueError(f"unknown multi-discrete method {name!r}")
        check_bins(bins, name)
        self.name = name
        self.action_size = action_size
        self.bins = bins
        self.hidden = tuple(hidden)
        self.num_heads = action_size
        self.values = bin_values(bins)
        self.layout = layout

    def head(self) -> nn.Module:
        if self.name == "multi_discrete":
            return MultiHead(self.action_size, self.bins)
        if self.name == "different_encoders":
            return PerJointEncoderHead(self.action_size, self.bins, self.hidden)
        if self.layout is None or not set(TASK_FEATURES + JOINT_FEATURES) <= set(self.layout):
            raise ValueError(f"action_space={self.name!r} needs an observation layout with the features "
                             f"{TASK_FEATURES + JOINT_FEATURES}; got {sorted(self.layout or {})}")
        task = tuple(i for f in TASK_FEATURES for i in range(self.layout[f].start, self.layout[f].stop))
        starts = tuple(self.layout[f].start for f in JOINT_FEATURES)
        return SeparatePolicyHead(self.action_size, self.bins, self.hidden, task, starts)

    def sample(self, params: Params, key: jax.Array) -> jax.Array:
        return D.multi_categorical_sample(key, params["logits"])

    def log_prob(self, params: Params, action: jax.Array) -> jax.Array:
        return D.multi_categorical_log_prob(params["logits"], action)

    def entropy(self, params: Params) -> jax.Array:
        return D.multi_categorical_entropy(params["logits"])

    def mode(self, params: Params) -> jax.Array:
        return D.multi_categorical_mode(params["logits"])

    def decode(self, action: jax.Array, env: Any, env_state: Any) -> jax.Array:
        return self.values[action]


class FlatDiscrete(ActionSpace):
    """One categorical over all K^nu bin combinations; action = the combination's index."""

    name = "flat_discrete"
    num_heads = 1

    def __init__(self, action_size: int, bins: int = 3):
        check_bins(bins, self.name)
        if bins**action_size > 100_000:
            raise ValueError(f"flat_discrete: bins={bins} gives {bins**action_size} actions; use bins=3")
        self.action_size = action_size
        self.bins = bins
        self.num_actions = bins**action_size
        self.values = bin_values(bins)
        # digit j of the index (most significant first) is joint j's bin
        self.radix = bins ** jnp.arange(action_size - 1, -1, -1)

    def head(self) -> nn.Module:
        return CategoricalHead(self.num_actions)

    def sample(self, params: Params, key: jax.Array) -> jax.Array:
        return D.categorical_sample(key, params["logits"])

    def log_prob(self, params: Params, action: jax.Array) -> jax.Array:
        return D.categorical_log_prob(params["logits"], action)[..., None]

    def entropy(self, params: Params) -> jax.Array:
        return D.categorical_entropy(params["logits"])[..., None]

    def mode(self, params: Params) -> jax.Array:
        return D.categorical_mode(params["logits"])

    def joint_bins(self, action: jax.Array) -> jax.Array:
        return (action[..., None] // self.radix) % self.bins

    def decode(self, action: jax.Array, env: Any, env_state: Any) -> jax.Array:
        return self.values[self.joint_bins(action)]
