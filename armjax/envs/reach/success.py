"""When a reach succeeds: at the first step within the radius (`Touch`), or
after staying within it, slowly, for a streak of steps (`Settle`).

`ArmReach` tells the mode whether the end effector is within the radius
(and clear of collisions) and how fast it moves; the mode says whether the
episode succeeded, and adds the settle shaping terms ("hold",
"arrival_speed") where their scales are on, in either mode.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from armjax.envs.reach import rewards
from armjax.envs.reach.config import SuccessConfig


class Touch:
    """Success, and the episode's end, at the first step within the radius."""

    def __init__(self, config: SuccessConfig, scales: dict[str, float]):
        self.config = config
        self.terms_on = tuple(k for k in ("hold", "arrival_speed") if scales.get(k))

    def judge(self, reached: jax.Array, speed: jax.Array, info: dict) -> jax.Array:
        """Whether the episode succeeds this step; may update `info["settled"]`."""
        return reached

    def terms(self, reached: jax.Array, speed: jax.Array) -> dict[str, jax.Array]:
        """The switched-on settle shaping terms, unscaled, in the reward's order."""
        terms = {"hold": lambda: rewards.hold(reached, speed, self.config.settle_speed),
                 "arrival_speed": lambda: rewards.arrival_speed(reached, speed)}
        return {k: terms[k]() for k in self.terms_on}


class Settle(Touch):
    """Success once within the radius and slower than `settle_speed` for
    `settle_steps` control steps in a row (`info["settled"]` counts them)."""

    def judge(self, reached: jax.Array, speed: jax.Array, info: dict) -> jax.Array:
        settled = jnp.where(reached & (speed <= self.config.settle_speed), info["settled"] + 1, 0)
        info["settled"] = settled
        return settled >= self.config.settle_steps


MODES: dict[str, type[Touch]] = {"touch": Touch, "settle": Settle}


def make(config: SuccessConfig, scales: dict[str, float]) -> Touch:
    """The task's success mode, `env.success.mode`."""
    return MODES[config.mode](config, scales)
