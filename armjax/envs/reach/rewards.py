"""The reach tasks' reward terms: one function per term, and their scales.

As in MuJoCo Playground, every term is a pure function of the step's
quantities; the reward is the sum of the terms, each times its scale in
`ReachConfig.reward_scales`. The optional terms are computed only when they
are switched on, so they cost nothing otherwise, not even a logged zero;
the optional parts of a task (`obstacles.py`, `self_collision.py`,
`success.py`) add theirs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

DEFAULT_REWARD_SCALES: dict[str, float] = {
    "distance": -2.0,  # × end-effector–target distance (m)
    "success": 10.0,  # once, when the target is reached
    "collision": -5.0,  # once, when a link touches an obstacle or the table
    "action_rate": -0.1,  # × ‖a − a_prev‖
    "joint_limit": -0.5,  # per joint beyond `joint_limit_fraction` of its range
    # on a collision, × the distance term for the steps the episode had left:
    # without it, ending an episode by crashing saves the distance penalty of
    # the remaining horizon, and crashing early beats reaching slowly
    "collision_horizon": 0.0,
    # per step, × how far the arm is inside `obstacles.proximity_margin` of an obstacle
    # (0 at the margin, 1 at contact): shaping that keeps a safety distance
    "proximity": 0.0,
    # the same for the arm against itself: × how far its closest checked link
    # pair is inside `self_collision.proximity_margin` (faded as "proximity" is)
    "self_proximity": 0.0,
    # settle mode's shaping: per step within success.radius and slower than
    # success.settle_speed ("hold"), and × the end-effector speed (m/s) within the
    # radius ("arrival_speed"): the streak the success needs, paid step by step
    "hold": 0.0,
    "arrival_speed": 0.0,
}


def distance(dist: jax.Array) -> jax.Array:
    return dist


def success(reached: jax.Array) -> jax.Array:
    return reached.astype(jnp.float32)


def collision(collided: jax.Array) -> jax.Array:
    return collided.astype(jnp.float32)


def action_rate(action: jax.Array, prev_action: jax.Array) -> jax.Array:
    return jnp.linalg.norm(action - prev_action)


def joint_limit(unit_qpos: jax.Array, fraction: float) -> jax.Array:
    """Joints beyond `fraction` of their range; `unit_qpos` is qpos mapped to [0, 1]."""
    return (jnp.abs(2.0 * unit_qpos - 1.0) > fraction).sum().astype(jnp.float32)


def proximity(clearance: jax.Array, dist: jax.Array, margin: float, fade: float) -> jax.Array:
    """How far inside `margin` of an obstacle the arm is (0 at the margin, 1
    at contact), faded to zero within `fade` of the target: a goal pose may
    lie inside the margin, and a full penalty there teaches hovering outside."""
    term = jnp.clip((margin - clearance) / margin, 0.0, 1.0)
    if fade > 0:
        term *= jnp.clip(dist / fade, 0.0, 1.0)
    return term


def hold(reached: jax.Array, speed: jax.Array, settle_speed: float) -> jax.Array:
    return (reached & (speed <= settle_speed)).astype(jnp.float32)


def arrival_speed(reached: jax.Array, speed: jax.Array) -> jax.Array:
    return jnp.where(reached, speed, 0.0)


def collision_horizon(
    collided: jax.Array, remaining: jax.Array, dist: jax.Array, distance_scale: float
) -> jax.Array:
    """The distance penalty of the steps a crash skips (already scaled)."""
    return collided * remaining * dist * distance_scale

