"""The reach tasks' observation: named features in a fixed layout.

One frame is the concatenation of `features(...)`, in order; `layout` gives
each feature's slice, so action spaces, deployment and analysis code read
features by name instead of by index. The task's parts append theirs
(`obstacles.py`, `self_collision.py`, the plan's); with `robust.history` > 1
the observation stacks that many frames, newest first
(`sim_to_real.SimToReal.stack`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from armjax.envs.reach.config import ReachConfig


TURN = 2 * np.pi * 1.01  # rad: a joint range beyond this has two angles for some poses


def turn_joints(config: ReachConfig, low: jax.Array, high: jax.Array) -> np.ndarray:
    """The joints whose range spans more than a full turn (`config.turn_obs`):
    there q and q ± 2π are one pose, which the [-1, 1] angle alone does not
    show, so their sine and cosine are observed too. "More than" by 1 %: a
    ±π joint written as ±3.1416 spans a turn only to its rounding."""
    if not config.turn_obs:
        return np.zeros(0, np.intp)
    return np.flatnonzero(np.asarray(high, np.float64) - np.asarray(low, np.float64) > TURN)


def feature_sizes(config: ReachConfig, nu: int, turns: np.ndarray) -> dict[str, int]:
    """The core's feature name → size of one frame, in frame order (the
    task's parts add theirs after these: obstacles, self clearances, plan);
    `turns`: the `turn_joints`."""
    sizes = {"qpos": nu, "qvel": nu, "ee": 3, "target": 3, "to_target": 3, "distance": 1, "prev_action": nu}
    if config.target_fine_scale > 0:
        sizes["to_target_fine"] = 3
    if turns.size:
        sizes["qpos_turn"] = 2 * turns.size
    return sizes


def layout(sizes: dict[str, int]) -> dict[str, slice]:
    """Feature name → its slice of a frame."""
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out


def features(
    config: ReachConfig, radius: float, joints: tuple[jax.Array, jax.Array, np.ndarray], qpos: jax.Array,
    qvel: jax.Array, ee: jax.Array, target: jax.Array, prev_action: jax.Array,
) -> list[jax.Array]:
    """The arm and target features: every position in workspace radii, joint
    angles in [-1, 1] over their range (`joints`: low, high and the
    `turn_joints`, whose (sin, cos) follow), velocities squashed by tanh."""
    low, high, turns = joints
    mid, half_range = (high + low) / 2, (high - low) / 2
    to_target = target - ee
    parts = [
        (qpos - mid) / half_range,
        jnp.tanh(qvel / config.velocity_obs_scale),
        ee / radius,
        target / radius,
        to_target / radius,
        jnp.linalg.norm(to_target)[None] / radius,
        prev_action,
    ]
    if config.target_fine_scale > 0:
        parts.append(jnp.tanh(to_target / config.target_fine_scale))
    if turns.size:
        parts.append(jnp.stack([jnp.sin(qpos[turns]), jnp.cos(qpos[turns])], axis=-1).ravel())
    return parts
