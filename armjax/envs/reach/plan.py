"""The plan a reach task follows: none. A task that follows one
(`armjax.envs.track.ArmTrack`) puts its own part in this place; `ArmReach`
calls the same five methods of either.

* `draw(keys, task, scene, sample)`: an episode's start, target, goal
  configuration, obstacles and the part's own info; here `sample`'s, drawn;
* `sizes(nu)` and `features(info, ctrl)`: the plan's observation features;
* `command(applied, info, ctrl)`: the action after the plan's own share of
  it (`ctrl`: the commanded targets it starts from);
* `terms(qpos, info, step)`: the plan's reward terms, already scaled.
"""

from __future__ import annotations

from typing import Any, Callable

import jax

# (keys, task) -> (start, target, goal configuration, obstacles or None, info)
Sample = Callable[[tuple, dict], tuple]


class NoPlan:
    """A task that reaches for its target directly: every episode drawn."""

    terms_on: tuple[str, ...] = ()

    def draw(self, keys: tuple, task: dict, scene: jax.Array | None, sample: Sample) -> tuple:
        return sample(keys, task)

    def sizes(self, nu: int) -> dict[str, int]:
        return {}

    def features(self, info: dict, ctrl: jax.Array) -> list[jax.Array]:
        return []

    def command(self, applied: jax.Array, info: dict, ctrl: jax.Array) -> jax.Array:
        return applied

    def terms(self, qpos: jax.Array, info: dict, step: jax.Array) -> dict[str, Any]:
        return {}
