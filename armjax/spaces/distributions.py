"""Action distributions as pure functions over arrays.

Every function is batched over leading dimensions and returns per-factor
values (one entry per categorical head or per Gaussian dimension), so the
spaces decide how factors are grouped into PPO heads.

Masks are boolean arrays broadcastable to the logits, True = allowed.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

_LOG_2PI = math.log(2.0 * math.pi)
_LOG_2 = math.log(2.0)
# finite rather than -inf: p·log p stays 0 and no NaN can leak into gradients
_MASKED = -1e9
# the largest |a| a tanh-Gaussian action is stored with (atanh(1 - 1e-6) ≈ 7.25):
# float32 tanh reaches exactly ±1 near |u| = 9, where atanh is infinite
_TANH_BOUND = 1.0 - 1e-6


# ------------------------------------------------------------- categorical
def masked_logits(logits: jax.Array, mask: jax.Array | None) -> jax.Array:
    """Logits with invalid entries replaced by a constant (zero gradient there)."""
    if mask is None:
        return logits
    return jnp.where(mask, logits, _MASKED)


def categorical_log_probs(logits: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Normalized log-probabilities over the last axis, (..., K)."""
    return jax.nn.log_softmax(masked_logits(logits, mask), axis=-1)


def categorical_sample(key: jax.Array, logits: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Indices (...) drawn from softmax(logits) over the last axis, never a masked one."""
    return jax.random.categorical(key, masked_logits(logits, mask), axis=-1)


def categorical_log_prob(
    logits: jax.Array, action: jax.Array, mask: jax.Array | None = None
) -> jax.Array:
    """log p(action), (...), for integer actions (...) and logits (..., K)."""
    logp = categorical_log_probs(logits, mask)
    return jnp.take_along_axis(logp, action[..., None].astype(jnp.int32), axis=-1)[..., 0]


def categorical_entropy(logits: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Entropy over the valid actions, (...)."""
    logp = categorical_log_probs(logits, mask)
    plogp = jnp.exp(logp) * logp
    if mask is not None:
        plogp = jnp.where(mask, plogp, 0.0)
    return -plogp.sum(-1)


def categorical_mode(logits: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    return jnp.argmax(masked_logits(logits, mask), axis=-1)


# Multi-categorical: logits (..., H, K) and actions (..., H), one factor per
# head. The categorical functions already act on the last axis, so these are
# the same functions under names that say what shape they expect.
multi_categorical_sample = categorical_sample
multi_categorical_log_prob = categorical_log_prob
multi_categorical_entropy = categorical_entropy
multi_categorical_mode = categorical_mode


# ------------------------------------------------------------------ Gaussian
def gaussian_sample(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    return mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, mean.dtype)


def gaussian_log_prob(mean: jax.Array, log_std: jax.Array, x: jax.Array) -> jax.Array:
    """Per-dimension log-density of a diagonal Gaussian, (..., D)."""
    z = (x - mean) * jnp.exp(-log_std)
    return -0.5 * z * z - log_std - 0.5 * _LOG_2PI


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Per-dimension differential entropy, (..., D)."""
    return log_std + 0.5 * (1.0 + _LOG_2PI)


# -------------------------------------------------------------- tanh-Gaussian
def tanh_log_det(u: jax.Array) -> jax.Array:
    """log |d tanh(u)/du| = log(1 − tanh²u), written to stay finite for large |u|."""
    return 2.0 * (_LOG_2 - u - jax.nn.softplus(-2.0 * u))


def tanh_gaussian_sample(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Squashed samples a = tanh(u), u ~ N(mean, σ²), kept strictly inside (−1, 1)."""
    a = jnp.tanh(gaussian_sample(key, mean, log_std))
    return jnp.clip(a, -_TANH_BOUND, _TANH_BOUND)


def tanh_gaussian_log_prob(mean: jax.Array, log_std: jax.Array, a: jax.Array) -> jax.Array:
    """Per-dimension log-density of a = tanh(u): log N(u) − log(1 − tanh²u)."""
    u = jnp.arctanh(jnp.clip(a, -_TANH_BOUND, _TANH_BOUND))
    return gaussian_log_prob(mean, log_std, u) - tanh_log_det(u)


_GH_NODES, _GH_WEIGHTS = np.polynomial.hermite_e.hermegauss(24)
_GH_WEIGHTS = _GH_WEIGHTS / _GH_WEIGHTS.sum()


def tanh_gaussian_entropy(mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Per-dimension entropy of tanh(u): H[u] + E[log(1 − tanh²u)].

    There is no closed form; the expectation is one-dimensional per action
    dimension, so Gauss–Hermite quadrature gives it deterministically and
    differentiably (no key needed, unlike a sample estimate).
    """
    nodes = jnp.asarray(_GH_NODES, mean.dtype)
    weights = jnp.asarray(_GH_WEIGHTS, mean.dtype)
    u = mean[..., None] + jnp.exp(log_std)[..., None] * nodes
    expected_log_det = (tanh_log_det(u) * weights).sum(-1)
    return gaussian_entropy(log_std) + expected_log_det


def tanh_gaussian_mode(mean: jax.Array) -> jax.Array:
    """tanh(mean): the squashed mean, used for deterministic evaluation."""
    return jnp.tanh(mean)


# ------------------------------------------------------------------- hybrid
def hybrid_sample(
    key: jax.Array, type_logits: jax.Array, mean: jax.Array, log_std: jax.Array
) -> dict[str, jax.Array]:
    """A type k ~ Cat(type_logits), then arguments from type k's Gaussian.

    `mean`/`log_std` are (..., T, D): the argument distribution for each
    type. Drawing the type first and indexing its row is the sequential
    (autoregressive) sampling; for type-independent arguments the rows are equal.
    """
    k_type, k_args = jax.random.split(key)
    kind = categorical_sample(k_type, type_logits)
    m, s = _select_type(mean, log_std, kind)
    return {"type": kind, "args": gaussian_sample(k_args, m, s)}


def _select_type(mean: jax.Array, log_std: jax.Array, kind: jax.Array) -> tuple[jax.Array, jax.Array]:
    idx = kind[..., None, None].astype(jnp.int32)
    m = jnp.take_along_axis(mean, idx, axis=-2)[..., 0, :]
    s = jnp.take_along_axis(log_std, idx, axis=-2)[..., 0, :]
    return m, s


def hybrid_log_prob(
    type_logits: jax.Array,
    mean: jax.Array,
    log_std: jax.Array,
    uses: jax.Array,
    action: dict[str, jax.Array],
) -> jax.Array:
    """(..., 2): [log p(type), log p(used arguments | type)].

    `uses` (T, D) marks which argument dimensions each type uses; the others
    contribute nothing, so changing them leaves the log-probability unchanged.
    """
    kind = action["type"]
    logp_type = categorical_log_prob(type_logits, kind)
    m, s = _select_type(mean, log_std, kind)
    used = jnp.asarray(uses)[kind.astype(jnp.int32)]
    per_dim = gaussian_log_prob(m, s, action["args"])
    logp_args = jnp.where(used, per_dim, 0.0).sum(-1)
    return jnp.stack([logp_type, logp_args], axis=-1)


def hybrid_entropy(
    type_logits: jax.Array, log_std: jax.Array, uses: jax.Array
) -> jax.Array:
    """(..., 2): [H(type), Σ_k p(k)·H(arguments | k)]; their sum is H(type, arguments).

    The chain rule for entropy with the exact expectation over types (not the
    sampled type), so it needs no action and has low variance.
    """
    p = jnp.exp(categorical_log_probs(type_logits))
    h_args = jnp.where(jnp.asarray(uses), gaussian_entropy(log_std), 0.0).sum(-1)  # (..., T)
    return jnp.stack([categorical_entropy(type_logits), (p * h_args).sum(-1)], axis=-1)


def hybrid_mode(type_logits: jax.Array, mean: jax.Array) -> dict[str, jax.Array]:
    kind = categorical_mode(type_logits)
    idx = kind[..., None, None]
    return {"type": kind, "args": jnp.take_along_axis(mean, idx, axis=-2)[..., 0, :]}
