"""What an episode is made of: start pose, target, obstacles, and the
analytic clearances between them and the arm's link capsules.

`Scene` holds the constants read off the model (the kinematic chain, home
pose, joint limits, which links the table can touch) and draws episodes
from keys alone, so a scene is the same on every backend and machine.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from armjax import geometry, kinematics, self_collision
from armjax.envs.reach.config import ReachConfig

OBSTACLE_SLOTS = 3  # obstacle bodies in scene_reach.xml
_FAR = np.array([0.0, 0.0, -10.0], np.float32)  # numpy: importing must not touch a device


def first_valid(valid: jax.Array, candidates: Any) -> Any:
    """The first candidate whose `valid` is set (the first one if none is)."""
    i = jnp.argmax(valid)
    return jax.tree.map(lambda c: c[i], candidates)


class Scene:
    """Sampling and clearances of the reach tasks for one model and config."""

    def __init__(self, model: mujoco.MjModel, chain: kinematics.Chain, config: ReachConfig):
        self.config = config
        # the link pairs a self-collision counts for (none when it is off)
        self.self_pairs = self_collision.acm_for(config.acm, model).pairs if config.self_collision else ()
        self.chain = chain
        self.nq = model.nq
        jnt = model.actuator_trnid[:, 0]  # the actuated joints, in actuator order
        self.lo = jnp.asarray(model.jnt_range[jnt, 0], jnp.float32)
        self.hi = jnp.asarray(model.jnt_range[jnt, 1], jnp.float32)
        key_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
        self.home = jnp.asarray(model.key_qpos[key_id] if key_id >= 0 else model.qpos0, jnp.float32)
        # the first moving link sits on the table by construction
        first_moving = min(b for b, q in enumerate(chain.body_qadr) if q >= 0)
        self.table_checked = jnp.asarray([b != first_moving for b in chain.capsule_body], bool)

    # ------------------------------------------------------------ clearances
    def table_clearance(self, caps: kinematics.Capsules) -> jax.Array:
        low = jnp.minimum(caps.a[:, 2], caps.b[:, 2]) - caps.radius - self.config.table_height
        return jnp.min(jnp.where(self.table_checked, low, jnp.inf))

    def obstacle_gap(self, caps: kinematics.Capsules, obstacles: dict, per_link: bool = False) -> jax.Array:
        """Clearance between every obstacle in `obstacles` (any leading shape) and the arm."""
        a = obstacles["center"] - obstacles["half_axis"]
        b = obstacles["center"] + obstacles["half_axis"]
        lead = (-1,) + (1,) * (a.ndim - 1)
        d = geometry.segment_segment_distance(
            caps.a.reshape(lead + (3,)), caps.b.reshape(lead + (3,)), a[None], b[None]
        )
        gap = d - caps.radius.reshape(lead) - obstacles["radius"][None]
        return gap if per_link else gap.min(axis=0)

    def self_clearance(self, caps: kinematics.Capsules) -> jax.Array:
        """The smallest clearance between two links the ACM checks; inf when off."""
        if not self.self_pairs:
            return jnp.asarray(jnp.inf, jnp.float32)
        return jnp.min(self.self_pair_clearance(caps))

    def self_pair_clearance(self, caps: kinematics.Capsules) -> jax.Array:
        """Each checked link pair's clearance, in the ACM's order."""
        return self_collision.pair_clearance(caps, self.self_pairs)

    def pose_clear(self, caps: kinematics.Capsules) -> jax.Array:
        """Whether a pose keeps `obstacle_margin` from the table (where checked)
        and `self_margin` between its links (some links sit 1.75 cm apart at home)."""
        c = self.config
        ok = self.self_clearance(caps) > c.self_margin
        if c.table_collision:
            ok &= self.table_clearance(caps) > c.obstacle_margin
        return ok

    def slot_clearance(self, caps: kinematics.Capsules, obstacles: dict) -> jax.Array:
        """Clearance (slots,) between the arm and each obstacle; inf for empty slots."""
        return jnp.where(obstacles["active"], self.obstacle_gap(caps, obstacles), jnp.inf)

    def link_slot_clearance(self, caps: kinematics.Capsules, obstacles: dict) -> jax.Array:
        """Clearance (links, slots) between each link capsule and each obstacle; inf for empty slots."""
        gap = self.obstacle_gap(caps, obstacles, per_link=True)
        return jnp.where(obstacles["active"][None], gap, jnp.inf)

    # -------------------------------------------------------------- sampling
    def _widened(self, key: jax.Array, n: int, scale: Any) -> jax.Array:
        """(n, nq) configurations of the whole joint range pulled toward home by `scale` < 1."""
        q = jax.random.uniform(key, (n, self.nq), minval=self.lo, maxval=self.hi)
        if isinstance(scale, float) and scale == 1.0:
            return q  # the config's constant: nothing to trace
        return jnp.clip(self.home + scale * (q - self.home), self.lo, self.hi)

    def start(self, key: jax.Array, task: dict) -> jax.Array:
        """Home ± init_noise, or ("full") the first of `sample_candidates`
        configurations from the (widened) joint range clear of the table and itself."""
        c = self.config
        if c.start_region == "home":
            noise = jax.random.uniform(key, self.home.shape, minval=-c.init_noise, maxval=c.init_noise)
            return jnp.clip(self.home + noise, self.lo, self.hi)
        q = self._widened(key, c.sample_candidates, task["workspace_scale"])
        ee, caps = jax.vmap(self.chain.ee_and_capsules)(q)
        valid = jax.vmap(self.pose_clear)(caps) & (ee[:, 2] >= c.min_target_height)
        return first_valid(valid, q)

    def _joint_candidates(self, key: jax.Array, n: int, task: dict) -> jax.Array:
        if self.config.target_region == "home":
            r = task["target_range"]
            return jnp.clip(self.home + jax.random.uniform(key, (n, self.nq), minval=-r, maxval=r), self.lo, self.hi)
        return jnp.clip(self._widened(key, n, task["workspace_scale"]), self.lo, self.hi)

    def target(self, key: jax.Array, task: dict) -> tuple[jax.Array, jax.Array]:
        """A reachable target and a joint configuration that reaches it."""
        c = self.config
        q = self._joint_candidates(key, c.sample_candidates, task)
        ee, caps = jax.vmap(self.chain.ee_and_capsules)(q)
        valid = (ee[:, 2] >= c.min_target_height) & jax.vmap(self.pose_clear)(caps)
        return first_valid(valid, (ee, q))

    def _obstacle_candidates(self, key: jax.Array, ee0: jax.Array, target: jax.Array, task: dict) -> dict:
        """(candidates, slots) obstacles near the start→target line, and how many are active."""
        c = self.config
        keys = jax.random.split(key, 7)
        shape = (c.obstacle_candidates, OBSTACLE_SLOTS)
        t = jax.random.uniform(keys[0], shape, minval=c.obstacle_path_span[0], maxval=c.obstacle_path_span[1])
        # later candidates stray further from the path, so short paths (where
        # the arm itself is near the line) still find room for an obstacle
        spread = jnp.linspace(1.0, 3.0, c.obstacle_candidates)[:, None, None]
        offset = jax.random.normal(keys[1], shape + (3,)) * task["obstacle_path_offset"] * spread
        center = ee0 + t[..., None] * (target - ee0) + offset
        radius = jax.random.uniform(keys[2], shape, minval=c.obstacle_radius[0], maxval=c.obstacle_radius[1])
        radius = radius * task["obstacle_scale"]
        direction = jax.random.normal(keys[3], shape + (3,))
        direction /= jnp.linalg.norm(direction, axis=-1, keepdims=True) + 1e-9
        half = jax.random.uniform(keys[4], shape, minval=c.obstacle_half_length[0],
                                  maxval=c.obstacle_half_length[1])
        is_capsule = jax.random.uniform(keys[5], shape) < c.capsule_probability
        half_axis = direction * jnp.where(is_capsule, half * task["obstacle_scale"], 0.0)[..., None]
        count = jax.random.randint(keys[6], (), task["min_obstacles"], task["max_obstacles"] + 1)
        active = jnp.broadcast_to(jnp.arange(OBSTACLE_SLOTS) < count, shape)
        return {"center": center, "half_axis": half_axis, "radius": radius, "active": active,
                "capsule": is_capsule}

    def obstacles(self, key: jax.Array, start: jax.Array, goal_q: jax.Array, ee0: jax.Array,
                  target: jax.Array, task: dict) -> dict:
        """Obstacles near the start→target line, clear of start and goal poses."""
        c = self.config
        cand = self._obstacle_candidates(key, ee0, target, task)
        # validity per (candidate, slot): clear of the arm at start and goal, above the table
        free_start = self.obstacle_gap(self.chain.capsules(start), cand) > c.obstacle_margin
        free_goal = self.obstacle_gap(self.chain.capsules(goal_q), cand) > c.obstacle_margin
        low = cand["center"][..., 2] - jnp.abs(cand["half_axis"][..., 2]) - cand["radius"]
        valid = free_start & free_goal & (low > c.table_height)
        # each slot takes its first valid candidate; a slot with none stays empty
        first = jnp.argmax(valid, axis=0)
        chosen = jax.tree.map(lambda x: x[first, jnp.arange(OBSTACLE_SLOTS)], cand)
        chosen["active"] = chosen["active"] & valid.any(axis=0)
        chosen["center"] = jnp.where(chosen["active"][:, None], chosen["center"], _FAR)
        return chosen
