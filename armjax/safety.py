"""The safety filter on commands: a pure function over one env state and its command.

It serves the compiled loop (held-out scenes with `safety=`) and a
robot-side check alike. It replaces a non-finite command by "hold", and
shortens a command whose joint targets would bring the arm nearer than
`min_clearance` to an obstacle or the table (the analytic capsule distances
the environment uses) to the longest of a few fractions of it that does not:
one that keeps the margin, or at least does not shrink it. Holding
(fraction 0) always qualifies.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from armjax import geometry
from armjax.envs.base import Env, State


# --------------------------------------------------------------- safety filter
@dataclasses.dataclass(frozen=True)
class SafetyConfig:
    min_clearance: float = 0.01  # m between the commanded arm and obstacles / table
    # tried longest first; the last must be 0 (hold), which always qualifies
    fractions: tuple[float, ...] = (1.0, 0.5, 0.25, 0.0)

    def __post_init__(self):
        if not self.fractions or self.fractions[-1] != 0.0:
            raise ValueError(f"fractions={self.fractions}: the last must be 0.0 (hold)")
        if self.min_clearance < 0:
            raise ValueError(f"min_clearance={self.min_clearance}: must be ≥ 0")


def safety_filter(env: Env, config: SafetyConfig = SafetyConfig()) -> Callable[[State, jax.Array], tuple]:
    """`(state, action) -> (safe action, flags)` for one env (vmap for a batch).

    flags: `nonfinite` (the command was replaced by hold) and `fraction`
    (the part of the command let through; < 1 where it was shortened).
    """
    fractions = jnp.asarray(config.fractions, jnp.float32)

    def check(state: State, action: jax.Array) -> tuple[jax.Array, dict]:
        finite = jnp.isfinite(action).all()
        action = jnp.clip(jnp.where(finite, action, 0.0), -1.0, 1.0)
        ctrl = state.physics.ctrl
        obstacles = state.info.get("obstacles")
        targets = jax.vmap(lambda f: env.commanded(ctrl, f * action))(fractions)
        margins = jax.vmap(lambda q: env.collision_margin(q, obstacles))(targets)
        own = jax.vmap(env.self_clearance)(targets)
        now, own_now = margins[-1], own[-1]  # the last fraction holds the current targets
        # the world's margin kept (or not shrunk), and the links kept apart (or not closer)
        ok = geometry.keeps_clear(margins, now, config.min_clearance) & geometry.keeps_clear(own, own_now, 0.0)
        fraction = fractions[jnp.argmax(ok)]
        return fraction * action, {"nonfinite": ~finite, "fraction": fraction}

    return check


def filtered_actor(env: Env, act: Callable, config: SafetyConfig = SafetyConfig()) -> Callable:
    """`act(states, key)` (`armjax.evaluate.make_actor`) with every command through the filter."""
    check = jax.vmap(safety_filter(env, config))

    def safe(states: State, key: jax.Array) -> jax.Array:
        return check(states, act(states, key))[0]

    return safe
