"""The obstacles of a reach task: where they are drawn, how far the arm
clears them, what the policy sees of them, and their reward term.

`make` builds `Obstacles` for a task that has them (`env.obstacles.max_count`
> 0) and `NoObstacles` otherwise; `ArmReach` calls the same methods of
either, so a task without obstacles traces none of their code. The scene's
obstacles are a dict of (slots, ...) arrays: `center`, `half_axis` (zero for
a sphere), `radius`, `active`, `capsule`.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from armjax import geometry, kinematics
from armjax.envs.reach import rewards
from armjax.envs.reach.config import OBSTACLE_SLOTS, ReachConfig

_FAR = np.array([0.0, 0.0, -10.0], np.float32)  # numpy: importing must not touch a device


def _no_features(seen: dict) -> list[jax.Array]:
    return []


def _no_terms(geo: dict) -> dict[str, jax.Array]:
    return {}


def gap(caps: kinematics.Capsules, obstacles: dict, per_link: bool = False) -> jax.Array:
    """Clearance between every obstacle in `obstacles` (any leading shape) and
    the arm: its nearest link, or (`per_link`) each link along a first axis."""
    a = obstacles["center"] - obstacles["half_axis"]
    b = obstacles["center"] + obstacles["half_axis"]
    lead = (-1,) + (1,) * (a.ndim - 1)
    d = geometry.segment_segment_distance(caps.a.reshape(lead + (3,)), caps.b.reshape(lead + (3,)), a[None], b[None])
    out = d - caps.radius.reshape(lead) - obstacles["radius"][None]
    return out if per_link else out.min(axis=0)


def slot_clearance(caps: kinematics.Capsules, obstacles: dict) -> jax.Array:
    """Clearance (slots,) between the arm and each obstacle; inf for empty slots."""
    return jnp.where(obstacles["active"], gap(caps, obstacles), jnp.inf)


def link_slot_clearance(caps: kinematics.Capsules, obstacles: dict) -> jax.Array:
    """Clearance (links, slots) between each link capsule and each obstacle; inf for empty slots."""
    return jnp.where(obstacles["active"][None], gap(caps, obstacles, per_link=True), jnp.inf)


class Obstacles:
    """1 to `OBSTACLE_SLOTS` obstacles near the straight start→target line."""

    enabled = True

    def __init__(self, config: ReachConfig, chain: kinematics.Chain):
        self.config, self.chain = config.obstacles, chain
        self.pose_margin, self.table_height = config.pose_margin, config.table_height
        self.scale, self.fade = config.clearance_obs_scale, config.proximity_fade
        self.terms_on = ("proximity",) if config.reward_scales.get("proximity") else ()
        # each link's clearance too, where the policy observes it
        links = self.config.link_clearance_obs
        self.clearances = self._per_link if links else self._per_slot
        self._link_features = self._links_seen if links else _no_features
        self.terms = self._proximity if self.terms_on else _no_terms

    # ------------------------------------------------------------- the task
    def task(self) -> dict[str, Any]:
        """The config's task parameters of the obstacles (`ArmReach.default_task`)."""
        c = self.config
        return {"min_obstacles": c.min_count, "max_obstacles": c.max_count, "obstacle_scale": 1.0,
                "obstacle_path_offset": c.path_offset}

    def bound(self, task: dict[str, jax.Array]) -> dict[str, jax.Array]:
        """A curriculum's task parameters, asking for fewer obstacles than the slots, never more."""
        top = self.config.max_count
        return {**task, "min_obstacles": jnp.clip(task["min_obstacles"], 0, top),
                "max_obstacles": jnp.clip(task["max_obstacles"], task["min_obstacles"], top)}

    def _candidates(self, key: jax.Array, ee0: jax.Array, target: jax.Array, task: dict) -> dict:
        """(candidates, slots) obstacles near the start→target line, and how many are active."""
        c = self.config
        keys = jax.random.split(key, 7)
        shape = (c.candidates, OBSTACLE_SLOTS)
        t = jax.random.uniform(keys[0], shape, minval=c.path_span[0], maxval=c.path_span[1])
        # later candidates stray further from the path, so short paths (where
        # the arm itself is near the line) still find room for an obstacle
        spread = jnp.linspace(1.0, 3.0, c.candidates)[:, None, None]
        offset = jax.random.normal(keys[1], shape + (3,)) * task["obstacle_path_offset"] * spread
        center = ee0 + t[..., None] * (target - ee0) + offset
        radius = jax.random.uniform(keys[2], shape, minval=c.radius[0], maxval=c.radius[1])
        radius = radius * task["obstacle_scale"]
        direction = jax.random.normal(keys[3], shape + (3,))
        direction /= jnp.linalg.norm(direction, axis=-1, keepdims=True) + 1e-9
        half = jax.random.uniform(keys[4], shape, minval=c.half_length[0], maxval=c.half_length[1])
        is_capsule = jax.random.uniform(keys[5], shape) < c.capsule_probability
        half_axis = direction * jnp.where(is_capsule, half * task["obstacle_scale"], 0.0)[..., None]
        count = jax.random.randint(keys[6], (), task["min_obstacles"], task["max_obstacles"] + 1)
        active = jnp.broadcast_to(jnp.arange(OBSTACLE_SLOTS) < count, shape)
        return {"center": center, "half_axis": half_axis, "radius": radius, "active": active,
                "capsule": is_capsule}

    def sample(self, key: jax.Array, start: jax.Array, goal_q: jax.Array, ee0: jax.Array, target: jax.Array,
               task: dict) -> dict:
        """Obstacles near the start→target line, clear of start and goal poses."""
        cand = self._candidates(key, ee0, target, task)
        # validity per (candidate, slot): clear of the arm at start and goal, above the table
        free_start = gap(self.chain.capsules(start), cand) > self.pose_margin
        free_goal = gap(self.chain.capsules(goal_q), cand) > self.pose_margin
        low = cand["center"][..., 2] - jnp.abs(cand["half_axis"][..., 2]) - cand["radius"]
        valid = free_start & free_goal & (low > self.table_height)
        # each slot takes its first valid candidate; a slot with none stays empty
        first = jnp.argmax(valid, axis=0)
        chosen = jax.tree.map(lambda x: x[first, jnp.arange(OBSTACLE_SLOTS)], cand)
        chosen["active"] = chosen["active"] & valid.any(axis=0)
        chosen["center"] = jnp.where(chosen["active"][:, None], chosen["center"], _FAR)
        return chosen

    def carry(self, obstacles: dict) -> dict:
        """What an episode's info keeps of its obstacles."""
        return {"obstacles": obstacles}

    # ----------------------------------------------------------- clearances
    def _per_slot(self, caps: kinematics.Capsules, obstacles: dict) -> dict[str, jax.Array]:
        per_slot = slot_clearance(caps, obstacles)
        return {"per_slot": per_slot, "clearance": jnp.min(per_slot)}

    def _per_link(self, caps: kinematics.Capsules, obstacles: dict) -> dict[str, jax.Array]:
        per_link = link_slot_clearance(caps, obstacles)
        per_slot = per_link.min(axis=0)
        return {"per_link": per_link, "per_slot": per_slot, "clearance": jnp.min(per_slot)}

    def world(self, margin: jax.Array, caps: kinematics.Capsules, obstacles: dict) -> jax.Array:
        """`margin` (the table's clearance, or inf), or the obstacles' where they are nearer."""
        return jnp.minimum(margin, jnp.min(slot_clearance(caps, obstacles)))

    def hit(self, geo: dict) -> jax.Array:
        return geo["clearance"] < 0.0

    # ------------------------------------------------ observation and reward
    def sizes(self, links: int) -> dict[str, int]:
        s = OBSTACLE_SLOTS
        sizes = dict(obstacle_position=3 * s, obstacle_half_axis=3 * s, obstacle_radius=s, obstacle_active=s,
                     nearest_obstacle=3, clearance=1)
        return {**sizes, "link_clearance": links} if self.config.link_clearance_obs else sizes

    def features(self, radius: float, ee: jax.Array, obstacles: dict, seen: dict) -> list[jax.Array]:
        """Each slot's obstacle relative to the end effector (zeros when empty),
        the nearest one again, and the clearances scaled to [0, 1]."""
        scale, per_slot = self.scale, seen["per_slot"]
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
        return parts + self._link_features(seen)

    def _links_seen(self, seen: dict) -> list[jax.Array]:
        """Each link's clearance to its nearest obstacle, scaled to [0, 1]."""
        return [jnp.clip(seen["per_link"].min(axis=1), 0.0, self.scale) / self.scale]

    def _proximity(self, geo: dict) -> dict[str, jax.Array]:
        """The "proximity" term, unscaled (`terms` where it is on)."""
        return {"proximity": rewards.proximity(geo["clearance"], geo["dist"], self.config.proximity_margin,
                                               self.fade)}


class NoObstacles:
    """A task without obstacles: every method is a constant."""

    enabled = False
    terms_on: tuple[str, ...] = ()

    def __init__(self, config: ReachConfig):
        self.path_offset = config.obstacles.path_offset

    def task(self) -> dict[str, Any]:
        return {"min_obstacles": 0, "max_obstacles": 0, "obstacle_scale": 1.0,
                "obstacle_path_offset": self.path_offset}

    def bound(self, task: dict[str, jax.Array]) -> dict[str, jax.Array]:
        return task

    def sample(self, *args: Any) -> None:
        return None

    def carry(self, obstacles: None) -> dict:
        return {}

    def clearances(self, caps: kinematics.Capsules, obstacles: None) -> dict:
        return {}

    def world(self, margin: jax.Array, caps: kinematics.Capsules, obstacles: None) -> jax.Array:
        return margin

    def hit(self, geo: dict) -> jax.Array:
        return jnp.zeros((), bool)

    def sizes(self, links: int) -> dict[str, int]:
        return {}

    def features(self, *args: Any) -> list[jax.Array]:
        return []

    terms = staticmethod(_no_terms)


def make(config: ReachConfig, chain: kinematics.Chain) -> Obstacles | NoObstacles:
    """The task's obstacles part: real where `config.obstacles.max_count` > 0."""
    return Obstacles(config, chain) if config.obstacles.enabled else NoObstacles(config)
