"""Scalar-expression algebra: vectors and 3×3 matrices as lists of scalars.

A scalar is a constant Python float or a traced JAX array. Products and sums
drop the constant zeros and ones at trace time, so a formula over a model's
principal axes and identity rotations costs only its nonzero terms, and under
`vmap` each scalar is one (N,) array: XLA sees fused elementwise loops over
the batch instead of batches of tiny matrix products (`armjax.kinematics`,
`armjax.physics.chain`).
"""

from __future__ import annotations

from typing import Union

import jax
import jax.numpy as jnp
import numpy as np

Scalar = Union[float, jax.Array]
Vec = list  # of Scalar


def floats(x: np.ndarray):
    return tuple(floats(r) for r in x) if np.ndim(x) > 1 else tuple(float(v) for v in x)


def is_const(x: Scalar, v: float) -> bool:
    return isinstance(x, float) and x == v


def mul(x: Scalar, y: Scalar) -> Scalar:
    if is_const(x, 0.0) or is_const(y, 0.0):
        return 0.0
    if is_const(x, 1.0):
        return y
    if is_const(y, 1.0):
        return x
    return x * y


def add(*terms: Scalar) -> Scalar:
    terms = [t for t in terms if not is_const(t, 0.0)]
    if not terms:
        return 0.0
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def neg(x: Scalar) -> Scalar:
    return 0.0 if is_const(x, 0.0) else -x


def sub(x: Scalar, y: Scalar) -> Scalar:
    return add(x, neg(y))


def dot(a: Vec, b: Vec) -> Scalar:
    return add(*(mul(x, y) for x, y in zip(a, b)))


def vadd(*vs: Vec) -> Vec:
    return [add(*xs) for xs in zip(*vs)]


def scale(v: Vec, s: Scalar) -> Vec:
    return [mul(x, s) for x in v]


def cross(a: Vec, b: Vec) -> Vec:
    return [sub(mul(a[1], b[2]), mul(a[2], b[1])),
            sub(mul(a[2], b[0]), mul(a[0], b[2])),
            sub(mul(a[0], b[1]), mul(a[1], b[0]))]


def mv(m: list, v: Vec) -> Vec:
    return [dot(row, v) for row in m]


def mm(a: list, b: list) -> list:
    cols = list(zip(*b))
    return [[dot(row, col) for col in cols] for row in a]


def axis_angle(axis: tuple, angle: Scalar) -> list:
    """Rotation by `angle` about a constant unit axis (Rodrigues, expanded)."""
    x, y, z = (float(a) for a in axis)
    c, s = jnp.cos(angle), jnp.sin(angle)
    t = 1.0 - c
    k = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]
    kk = floats(np.array(k) @ np.array(k))
    return [[add(float(i == j), mul(k[i][j], s), mul(kk[i][j], t)) for j in range(3)] for i in range(3)]
