"""Scalar-expression algebra: vectors and 3×3 matrices as lists of scalars.

A scalar is a constant Python float or a traced JAX array. Products and sums
drop the constant zeros and ones at trace time, so a formula over a model's
principal axes and identity rotations costs only its nonzero terms, and under
`vmap` each scalar is one (N,) array: XLA sees fused elementwise loops over
the batch instead of batches of tiny matrix products (`armjax.kinematics`,
`armjax.physics.chain`).
"""

from __future__ import annotations

from typing import Any, Union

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


def axis_angle(axis: tuple, angle: Scalar, cos_sin: tuple | None = None) -> list:
    """Rotation by `angle` about a constant unit axis (Rodrigues, expanded);
    `cos_sin`: the angle's (cos, sin) when computed already (`cos_sin_once`)."""
    x, y, z = (float(a) for a in axis)
    c, s = cos_sin if cos_sin is not None else (jnp.cos(angle), jnp.sin(angle))
    t = 1.0 - c
    k = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]
    kk = floats(np.array(k) @ np.array(k))
    return [[add(float(i == j), mul(k[i][j], s), mul(kk[i][j], t)) for j in range(3)] for i in range(3)]


# XLA:CPU fuses every consumer of an elementwise value with its own copy of
# its producers (sin and cos count as cheap), so without a boundary each
# entry of a pose or of the mass matrix recomputed the chain, libm's sin and
# cos included: every joint's sin and cos appeared 22 times in the compiled
# physics substep, and the backward pass of `jax.grad` compiled for minutes.
# `optimization_barrier` is dropped before fusion there; a loop is not. The
# CPU's fence is a while loop whose trip count XLA cannot know: 0, or 2 where
# the first value holds a NaN, and whose body swaps the values in pairs, so
# that they come out unchanged either way and the body costs no kernels.
# Under `vmap` the count stays one scalar for the batch (`custom_vmap`):
# batched, it would put a select per value in the body. On a GPU such a loop
# costs a sync with the host each time, and the env step ran at a third of
# its speed: there the fence is `optimization_barrier` (measured in
# benchmarks/results/choices.md). The fence has a VJP (the cotangents fenced
# too) but no JVP: reverse-mode autodiff only.


def _partners(values: tuple) -> tuple[tuple, list[int]]:
    """(the values, padded, each index's swap partner, of the same shape and
    dtype): a group of odd size pairs its last value with a copy of its first."""
    groups: dict = {}
    for k, v in enumerate(values):
        groups.setdefault((jnp.shape(v), jnp.result_type(v)), []).append(k)
    carried, partner = list(values), {}
    for ks in groups.values():
        if len(ks) % 2:
            carried.append(values[ks[0]])
            ks = ks + [len(carried) - 1]
        for a, b in zip(ks[::2], ks[1::2]):
            partner[a], partner[b] = b, a
    return tuple(carried), [partner[k] for k in range(len(carried))]


@jax.custom_batching.custom_vmap
def _loop_fence(xs: tuple) -> tuple:
    carried, partner = _partners(tuple(xs))
    runs = 2 * jnp.isnan(xs[0]).any().astype(jnp.int32)  # two swaps undo each other

    def body(state):
        i, values = state
        return i + 1, tuple(values[p] for p in partner)

    return jax.lax.while_loop(lambda state: state[0] < runs, body, (jnp.int32(0), carried))[1][:len(xs)]


@_loop_fence.def_vmap
def _loop_fence_batched(axis_size: int, in_batched: list, xs: tuple) -> tuple:
    return _loop_fence(xs), in_batched[0]


def _platform_fence(xs: tuple) -> tuple:
    return jax.lax.platform_dependent(xs, cpu=_loop_fence, default=jax.lax.optimization_barrier)


@jax.custom_vjp
def _fence(xs: tuple) -> tuple:
    return _platform_fence(xs)


_fence.defvjp(lambda xs: (_platform_fence(xs), None), lambda _, ct: (_platform_fence(ct),))


def computed_once(tree: Any) -> Any:
    """`tree` (of scalars) as it is, each traced leaf stored once for all its consumers."""
    leaves, treedef = jax.tree.flatten(tree)
    # a value the tree holds twice (a symmetric matrix's mirrored entries) is fenced once
    unique = {id(x): x for x in leaves if not isinstance(x, float)}
    if unique:
        fenced = dict(zip(unique, _fence(tuple(unique.values()))))
        leaves = [x if isinstance(x, float) else fenced[id(x)] for x in leaves]
    return jax.tree.unflatten(treedef, leaves)


def cos_sin_once(angles: Vec) -> list[tuple[Scalar, Scalar]]:
    """(cos, sin) of each angle, computed once for all their consumers: a
    pose's entries each use several joints' (measured: the reach env's step
    with its self-collision check, 1024 envs, 2.4x faster)."""
    return computed_once([(jnp.cos(a), jnp.sin(a)) for a in angles])
