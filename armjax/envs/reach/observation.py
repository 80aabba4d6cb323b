"""The reach tasks' observation: named features in a fixed layout.

One frame is the concatenation of `features(...)`, in order; `layout` gives
each feature's slice, so action spaces, deployment and analysis code read
features by name instead of by index. With `history` > 1 the observation
stacks that many frames, newest first (`armjax.envs.robust.push_history`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from armjax.envs.reach.config import ReachConfig


def feature_sizes(config: ReachConfig, nu: int, links: int, slots: int, self_pairs: int) -> dict[str, int]:
    """Feature name → size of one frame, in frame order."""
    sizes = {"qpos": nu, "qvel": nu, "ee": 3, "target": 3, "to_target": 3, "distance": 1, "prev_action": nu}
    if config.target_fine_scale > 0:
        sizes["to_target_fine"] = 3
    if config.has_obstacles:
        sizes.update(obstacle_position=3 * slots, obstacle_half_axis=3 * slots, obstacle_radius=slots,
                     obstacle_active=slots, nearest_obstacle=3, clearance=1)
        if config.link_clearance_obs:
            sizes["link_clearance"] = links
    if config.self_clearance_obs:
        sizes["self_clearance"] = self_pairs
    if config.track_bank:
        sizes.update(plan=nu * len(config.track_lookahead), plan_left=1)
    return sizes


def layout(sizes: dict[str, int]) -> dict[str, slice]:
    """Feature name → its slice of a frame."""
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out


def features(
    config: ReachConfig, radius: float, mid: jax.Array, half_range: jax.Array, qpos: jax.Array,
    qvel: jax.Array, ee: jax.Array, target: jax.Array, prev_action: jax.Array,
) -> list[jax.Array]:
    """The arm and target features: every position in workspace radii, joint
    angles in [-1, 1] over their range, velocities squashed by tanh."""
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
    return parts


def obstacle_features(
    config: ReachConfig, radius: float, ee: jax.Array, obstacles: dict, per_slot: jax.Array,
    per_link: jax.Array | None,
) -> list[jax.Array]:
    """Each slot's obstacle relative to the end effector (zeros when empty),
    the nearest one again, and the clearances scaled to [0, 1]."""
    scale = config.clearance_obs_scale
    nearest = jnp.argmin(per_slot)
    active = obstacles["active"][:, None]
    rel = jnp.where(active, obstacles["center"] - ee, 0.0)
    parts = [
        (rel / radius).ravel(),
        jnp.where(active, obstacles["half_axis"] / radius, 0.0).ravel(),
        jnp.where(obstacles["active"], obstacles["radius"] / radius, 0.0),
        obstacles["active"].astype(jnp.float32),
        rel[nearest] / radius,
        jnp.clip(per_slot[nearest], 0.0, scale)[None] / scale,
    ]
    if per_link is not None:
        parts.append(jnp.clip(per_link.min(axis=1), 0.0, scale) / scale)
    return parts


def self_clearance_features(config: ReachConfig, per_pair: jax.Array) -> list[jax.Array]:
    """Each checked link pair's clearance, scaled to [0, 1]."""
    scale = config.clearance_obs_scale
    return [jnp.clip(per_pair, 0.0, scale) / scale]
