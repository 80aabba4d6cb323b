"""`ArmWorld`: the arm in its world, as the reach tasks and the layers above
them (action spaces, planning, safety, deployment) read it.

The physics backend, the kinematic chain, the joint limits and the targets
an action commands; the table, the obstacles (`obstacles.py`) and the arm's
clearance to itself (`self_collision.py`). The task on top of it
(`env.ArmReach`) draws episodes and pays for them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from armjax import kinematics, physics as physics_lib, robots
from armjax.envs.base import Env, PhysicsState
from armjax.envs.reach import obstacles as obstacles_lib, observation, self_collision
from armjax.envs.reach.config import OBSTACLE_SLOTS, ReachConfig
from armjax.envs.reach.scene import Scene


def _velocity_limits(c: ReachConfig, model: mujoco.MjModel) -> tuple[float, ...]:
    """`env.velocity_limits`, else the ones the arm's model records; one per actuator."""
    limits = c.velocity_limits or robots.velocity_limits(model)
    if limits is None:
        raise ValueError(f"env.velocity_limits=null, and the arm {c.robot!r} records none (a URDF's <limit "
                         f"velocity=...> does): set env.velocity_limits=[...], rad/s, {model.nu} of them")
    if len(limits) != model.nu:
        raise ValueError(f"env.velocity_limits has {len(limits)} entries, the model {model.nu} actuators")
    return tuple(float(v) for v in limits)


class ArmWorld(Env):
    """An arm of `config.scene` with its table, obstacles and self-collision parts."""

    obstacle_slots = OBSTACLE_SLOTS

    def __init__(self, config: ReachConfig, model: mujoco.MjModel | None = None):
        self.config = c = config
        model = robots.scene_model(c.robot, c.scene) if model is None else model
        self.physics = physics_lib.make(c.physics, model, c.ctrl_dt, constraints=c.constraints)
        self.model = self.physics.model
        self.velocity_limits = _velocity_limits(c, self.model)
        self.chain = kinematics.chain_from_model(self.model)
        self.self_collision = self_collision.make(c, self.model, self.chain)
        self.obstacles = obstacles_lib.make(c, self.chain)
        self.scene = Scene(self.model, self.chain, c, self.self_collision)
        self.joint_low, self.joint_high = self.scene.lo, self.scene.hi
        self.turns = observation.turn_joints(c, self.joint_low, self.joint_high)  # joints of more than a turn
        self.step_size = jnp.asarray(self.velocity_limits, jnp.float32) * c.ctrl_dt
        self.workspace_radius = float(np.linalg.norm(np.asarray(self.chain.ee_pos(jnp.zeros(self.model.nq)))))

    @property
    def action_size(self) -> int:
        return self.model.nu

    @property
    def has_obstacles(self) -> bool:
        return self.obstacles.enabled

    @property
    def episode_length(self) -> int:
        return self.config.episode_length

    def clearance(self, qpos: jax.Array, obstacles: dict) -> jax.Array:
        """The arm's smallest distance to any active obstacle (m); inf if none."""
        return jnp.min(obstacles_lib.slot_clearance(self.chain.capsules(qpos), obstacles))

    def collision_margin(self, qpos: jax.Array, obstacles: dict | None) -> jax.Array:
        """The distance (m) by which the arm at `qpos` clears the world (the table
        where it is checked, the obstacles); < 0 is a collision. Its links clear
        each other by `self_clearance`: they sit 1.75 cm apart at home, so the
        two take different margins."""
        caps = self.chain.capsules(qpos)
        margin = jnp.asarray(jnp.inf, jnp.float32)
        if self.config.table_collision:
            margin = jnp.minimum(margin, self.scene.table_clearance(caps))
        return self.obstacles.world(margin, caps, obstacles)

    def self_clearance(self, qpos: jax.Array) -> jax.Array:
        """The smallest distance (m) between two checked links; < 0 is a
        self-collision, inf when self-collision is off."""
        return self.self_collision.clearance(self.chain.capsules(qpos))

    def commanded(self, ctrl: jax.Array, action: jax.Array) -> jax.Array:
        """The joint position targets after `action` (in [-1, 1]) is applied to targets `ctrl`."""
        return jnp.clip(ctrl + action * self.step_size, self.joint_low, self.joint_high)

    def integrate(self, p: PhysicsState, ctrl: jax.Array, dynamics: dict | None) -> tuple[PhysicsState, jax.Array]:
        """(the next physics state, whether it diverged): a diverged arm is put
        back where it was, at rest (the task then ends its episode)."""
        qpos, qvel = self.physics.step(p.qpos, p.qvel, ctrl, dynamics)
        diverged = ~(jnp.isfinite(qpos).all() & jnp.isfinite(qvel).all())
        qpos = jnp.where(diverged, p.qpos, qpos)
        qvel = jnp.where(diverged, jnp.zeros_like(qvel), qvel)
        return PhysicsState(qpos=qpos, qvel=qvel, ctrl=ctrl), diverged
