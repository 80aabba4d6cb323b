"""Closed-form distances between segments and points, for capsule clearance.

A capsule is a segment with a radius and a sphere is a capsule of zero length,
so every arm–obstacle clearance is a segment–segment distance minus radii.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import Array

_EPS = 1e-9


def keeps_clear(new: Array, now: Array, margin: float) -> Array:
    """Whether a move to clearance `new` is allowed from clearance `now`: it
    keeps at least `margin`, or does not come closer than it is (a safety
    rule: moving apart is always let through)."""
    return (new >= margin) | (new >= now)


def point_segment_distance(p: Array, a: Array, b: Array) -> Array:
    """Distance from point p to segment ab; all (..., 3)."""
    ab = b - a
    t = jnp.clip(jnp.sum((p - a) * ab, -1) / (jnp.sum(ab * ab, -1) + _EPS), 0.0, 1.0)
    return jnp.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _unstack(x: Array) -> tuple[Array, Array, Array]:
    return x[..., 0], x[..., 1], x[..., 2]


def _dot(u: tuple, v: tuple) -> Array:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def segment_segment_distance(p1: Array, q1: Array, p2: Array, q2: Array) -> Array:
    """Shortest distance between segments p1q1 and p2q2; all (..., 3).

    Minimizes |(p1 + s d1) - (p2 + t d2)| over s, t in [0, 1]: take the
    unconstrained s, clamp it, solve t for it, clamp t, and re-solve s for the
    clamped t (Ericson, Real-Time Collision Detection, 5.1.9), with the
    zero-length cases made branch-free.

    Written per coordinate, without reductions over the last axis: XLA:CPU
    then evaluates the whole formula as one elementwise loop, where sums
    over a size-3 axis would each be a kernel of their own (measured: the
    obstacle env's control step at 1024 envs takes 0.88x the time).
    """
    p1, q1, p2, q2 = map(_unstack, (p1, q1, p2, q2))
    d1 = tuple(q - p for q, p in zip(q1, p1))
    d2 = tuple(q - p for q, p in zip(q2, p2))
    r = tuple(a - b for a, b in zip(p1, p2))
    a = _dot(d1, d1)
    e = _dot(d2, d2)
    f = _dot(d2, r)
    c = _dot(d1, r)
    b = _dot(d1, d2)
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
    closest = tuple((x1 + s * u1) - (x2 + t * u2) for x1, u1, x2, u2 in zip(p1, d1, p2, d2))
    return jnp.sqrt(_dot(closest, closest))
