"""Closed-form distances between segments and points, for capsule clearance.

A capsule is a segment with a radius and a sphere is a capsule of zero length,
so every arm–obstacle clearance is a segment–segment distance minus radii.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

_EPS = 1e-9


def point_segment_distance(p: Array, a: Array, b: Array) -> Array:
    """Distance from point p to segment ab; all (..., 3)."""
    ab = b - a
    t = jnp.clip(jnp.sum((p - a) * ab, -1) / (jnp.sum(ab * ab, -1) + _EPS), 0.0, 1.0)
    return jnp.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def segment_segment_distance(p1: Array, q1: Array, p2: Array, q2: Array) -> Array:
    """Shortest distance between segments p1q1 and p2q2; all (..., 3).

    Minimizes |(p1 + s d1) - (p2 + t d2)| over s, t in [0, 1]: take the
    unconstrained s, clamp it, solve t for it, clamp t, and re-solve s for the
    clamped t (Ericson, Real-Time Collision Detection, 5.1.9), with the
    zero-length cases made branch-free.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = jnp.sum(d1 * d1, -1)
    e = jnp.sum(d2 * d2, -1)
    f = jnp.sum(d2 * r, -1)
    c = jnp.sum(d1 * r, -1)
    b = jnp.sum(d1 * d2, -1)
    denom = a * e - b * b
    # general case: unconstrained s, clamped; a point-like second segment
    # (e ~ 0) leaves s to be found against that point alone
    s_free = jnp.where(denom > _EPS, (b * f - c * e) / jnp.maximum(denom, _EPS), 0.0)
    s_point = -c / jnp.maximum(a, _EPS)
    s = jnp.clip(jnp.where(e > _EPS, s_free, s_point), 0.0, 1.0)
    t = jnp.where(e > _EPS, (b * s + f) / jnp.maximum(e, _EPS), 0.0)
    t_clamped = jnp.clip(t, 0.0, 1.0)
    s_resolved = jnp.clip((b * t_clamped - c) / jnp.maximum(a, _EPS), 0.0, 1.0)
    s = jnp.where((t != t_clamped) & (a > _EPS), s_resolved, jnp.where(a > _EPS, s, 0.0))
    t = t_clamped
    closest = (p1 + s[..., None] * d1) - (p2 + t[..., None] * d2)
    return jnp.linalg.norm(closest, axis=-1)
