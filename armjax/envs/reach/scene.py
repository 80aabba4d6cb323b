"""Where an episode starts and what it reaches for: start poses and
targets, drawn clear of the table and of the arm itself.

`Scene` holds the constants read off the model (the kinematic chain, home
pose, joint limits, which links the table can touch) and draws episodes
from keys alone, so a scene is the same on every backend and machine.
Obstacles are drawn by the task's obstacles part (`obstacles.py`).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import mujoco

from armjax import kinematics
from armjax.envs.reach.config import ReachConfig
from armjax.envs.reach.self_collision import NoSelfCollision, SelfCollision


def first_valid(valid: jax.Array, candidates: Any) -> Any:
    """The first candidate whose `valid` is set (the first one if none is)."""
    i = jnp.argmax(valid)
    return jax.tree.map(lambda c: c[i], candidates)


class Scene:
    """Start and target sampling of the reach tasks for one model and config."""

    def __init__(self, model: mujoco.MjModel, chain: kinematics.Chain, config: ReachConfig,
                 own: SelfCollision | NoSelfCollision):
        self.config = config
        self.own = own  # the arm's clearance to itself, kept in sampled poses
        self.chain = chain
        self.nq = model.nq
        jnt = model.actuator_trnid[:, 0]  # the actuated joints, in actuator order
        self.lo = jnp.asarray(model.jnt_range[jnt, 0], jnp.float32)
        self.hi = jnp.asarray(model.jnt_range[jnt, 1], jnp.float32)
        # poses are drawn from one turn of each joint, centred on its range: a
        # multi-turn joint (a UR's +-2 pi) reaches nothing new past one turn,
        # and starts and goals turns apart would ask moves no episode allows
        mid = (self.lo + self.hi) / 2
        self.draw_lo, self.draw_hi = jnp.maximum(self.lo, mid - jnp.pi), jnp.minimum(self.hi, mid + jnp.pi)
        key_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
        self.home = jnp.asarray(model.key_qpos[key_id] if key_id >= 0 else model.qpos0, jnp.float32)
        # the first moving link sits on the table by construction
        first_moving = min(b for b, q in enumerate(chain.body_qadr) if q >= 0)
        self.table_checked = jnp.asarray([b != first_moving for b in chain.capsule_body], bool)

    # ------------------------------------------------------------ clearances
    def table_clearance(self, caps: kinematics.Capsules) -> jax.Array:
        low = jnp.minimum(caps.a[:, 2], caps.b[:, 2]) - caps.radius - self.config.table_height
        return jnp.min(jnp.where(self.table_checked, low, jnp.inf))

    def pose_clear(self, caps: kinematics.Capsules) -> jax.Array:
        """Whether a pose keeps `pose_margin` from the table (where checked) and
        `self_collision.margin` between its links (some sit 1.75 cm apart at home)."""
        c = self.config
        ok = self.own.clearance(caps) > c.self_collision.margin
        if c.table_collision:
            ok &= self.table_clearance(caps) > c.pose_margin
        return ok

    # -------------------------------------------------------------- sampling
    def _widened(self, key: jax.Array, n: int, scale: Any) -> jax.Array:
        """(n, nq) configurations of the joint range (one turn of each joint)
        pulled toward home by `scale` < 1."""
        q = jax.random.uniform(key, (n, self.nq), minval=self.draw_lo, maxval=self.draw_hi)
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
