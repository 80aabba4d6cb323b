"""Clearances between the arm's own links, for the envs, the planner's checker
and the safety filter.

Every link carries one collision capsule (geom group 3, see `armjax.urdf`),
so a self-clearance is a segment-segment distance minus two radii, computed
for all checked pairs in one batched call, as the obstacle clearances of
`armjax.envs.reach.scene` are. They are float32, as the envs are.

The analytic clearances agree with MuJoCo's collision detection on the same
capsules (tests/test_self_collision.py): over 2000 random configurations
`mujoco.mj_geomDistance` differs by at most ~1e-6 m (the float32 capsules),
and MuJoCo with the capsules made collidable reports exactly the pairs that
have a negative clearance, adjacent pairs excluded by its parent filter.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from armjax import geometry, kinematics
from armjax.self_collision.matrix import ACM

__all__ = ["pair_clearance", "self_clearance"]


def _pair_index(pairs: ACM | Sequence[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    pairs = pairs.pairs if isinstance(pairs, ACM) else pairs
    idx = np.asarray(pairs, dtype=np.int32).reshape(-1, 2)
    return idx[:, 0], idx[:, 1]


def pair_clearance(caps: kinematics.Capsules, pairs: ACM | Sequence[tuple[int, int]]) -> jax.Array:
    """Clearance (m) of each pair (..., P): capsule distance minus radii; negative = overlap.

    `caps` may carry leading batch axes (a, b: (..., n, 3), radius (n,) or (..., n)).
    """
    a, b, r = caps.a, caps.b, caps.radius
    # one distance per pair from static slices: indexing with the pair arrays
    # would gather, and XLA:CPU then ran the whole step's self-check 10-15x slower
    gaps = [geometry.segment_segment_distance(a[..., i, :], b[..., i, :], a[..., j, :], b[..., j, :])
            - r[..., i] - r[..., j] for i, j in zip(*(idx.tolist() for idx in _pair_index(pairs)))]
    return jnp.stack(gaps, axis=-1) if gaps else jnp.zeros(a.shape[:-2] + (0,), a.dtype)


def self_clearance(chain: kinematics.Chain, pairs: ACM | Sequence[tuple[int, int]],
                   qpos: jax.Array) -> jax.Array:
    """The smallest clearance (m) over `pairs` (an ACM: its checked pairs) at `qpos`;
    negative = self-collision, inf without pairs. Jittable and vmappable."""
    if len(_pair_index(pairs)[0]) == 0:
        return jnp.asarray(jnp.inf, jnp.float32)
    return jnp.min(pair_clearance(chain.capsules(qpos), pairs), axis=-1)
