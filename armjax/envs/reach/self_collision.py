"""The arm against itself in a reach task: the clearances of the link pairs
the allowed-collision matrix checks, their observation, the guard that holds
commands into the arm itself, and the "self_proximity" term.

`make` builds `SelfCollision` where `env.self_collision.enabled` and
`NoSelfCollision` otherwise (a clearance of inf, nothing observed, nothing
held); each sub-option (observation, guard, term) is chosen once here, so
the traced step branches on none of them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco

from armjax import geometry, kinematics, robots, self_collision as arm_self
from armjax.envs.reach import rewards
from armjax.envs.reach.config import ReachConfig


def let_through(ctrl: jax.Array, new: jax.Array) -> tuple[jax.Array, jax.Array]:
    """No guard: the new targets, never held."""
    return new, jnp.zeros((), bool)


def _no_features(seen: dict) -> list[jax.Array]:
    return []


def _no_terms(geo: dict) -> dict[str, jax.Array]:
    return {}


class SelfCollision:
    """The checked link pairs of the arm's ACM (or `env.self_collision.acm`'s)."""

    def __init__(self, config: ReachConfig, model: mujoco.MjModel, chain: kinematics.Chain):
        c = self.config = config.self_collision
        self.chain = chain
        self.acm = robots.acm(config.robot, model) if c.acm is None else arm_self.acm_for(c.acm, model)
        self.pairs = self.acm.pairs
        self.scale, self.fade = config.clearance_obs_scale, config.proximity_fade
        self.terms_on = ("self_proximity",) if config.reward_scales.get("self_proximity") else ()
        self.guard = self._hold if c.guard is not None else let_through
        self.features = self._pair_features if c.clearance_obs else _no_features
        self.terms = self._proximity if self.terms_on else _no_terms

    def pair_clearance(self, caps: kinematics.Capsules) -> jax.Array:
        """Each checked link pair's clearance, in the ACM's order."""
        return arm_self.pair_clearance(caps, self.pairs)

    def clearance(self, caps: kinematics.Capsules) -> jax.Array:
        """The smallest clearance between two checked links; < 0 is a self-collision."""
        return jnp.min(self.pair_clearance(caps))

    def clearances(self, caps: kinematics.Capsules) -> dict[str, jax.Array]:
        """The geometry's entries: each pair's clearance (read where observed) and the smallest."""
        per_pair = self.pair_clearance(caps)
        return {"self_pairs": per_pair, "self": per_pair.min()}

    def _hold(self, ctrl: jax.Array, new: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(the targets to apply, whether the guard held them): `ctrl` where
        `new` would bring two links within the guard's margin and closer than
        `ctrl` has them (moving apart is always let through)."""
        then, now = self.clearance(self.chain.capsules(new)), self.clearance(self.chain.capsules(ctrl))
        held = ~geometry.keeps_clear(then, now, self.config.guard)
        return jnp.where(held, ctrl, new), held

    def sizes(self) -> dict[str, int]:
        return {"self_clearance": len(self.pairs)} if self.config.clearance_obs else {}

    def _pair_features(self, seen: dict) -> list[jax.Array]:
        """Each checked link pair's clearance, scaled to [0, 1] (`features` where observed)."""
        return [jnp.clip(seen["self_pairs"], 0.0, self.scale) / self.scale]

    def _proximity(self, geo: dict) -> dict[str, jax.Array]:
        """The "self_proximity" term, unscaled (`terms` where it is on)."""
        return {"self_proximity": rewards.proximity(geo["self"], geo["dist"], self.config.proximity_margin,
                                                    self.fade)}


class NoSelfCollision:
    """Self-collision off: the links never collide, nothing is held."""

    acm = None
    pairs: tuple[tuple[int, int], ...] = ()
    terms_on: tuple[str, ...] = ()
    guard = staticmethod(let_through)
    features = staticmethod(_no_features)
    terms = staticmethod(_no_terms)

    def pair_clearance(self, caps: kinematics.Capsules) -> jax.Array:
        return jnp.zeros((0,), jnp.float32)

    def clearance(self, caps: kinematics.Capsules) -> jax.Array:
        return jnp.asarray(jnp.inf, jnp.float32)

    def clearances(self, caps: kinematics.Capsules) -> dict[str, jax.Array]:
        return {"self": self.clearance(caps)}

    def sizes(self) -> dict[str, int]:
        return {}


def make(config: ReachConfig, model: mujoco.MjModel, chain: kinematics.Chain) -> SelfCollision | NoSelfCollision:
    """The task's self-collision part: real where `env.self_collision.enabled`."""
    return SelfCollision(config, model, chain) if config.self_collision.enabled else NoSelfCollision()
