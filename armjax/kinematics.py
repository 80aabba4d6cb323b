"""Forward kinematics of a serial arm, in JAX, read off an `mujoco.MjModel`.

The task needs end-effector and link-capsule poses every control step. Computing
them here from qpos keeps both physics backends down to (qpos, qvel) in and out,
makes the two give identical observations, and gives `jax.jacfwd` Jacobians for
Cartesian action decoders.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=np.float64))
    return m.reshape(3, 3)


def _axis_angle(axis: jax.Array, angle: jax.Array) -> jax.Array:
    """Rotation matrix about a unit `axis` by `angle` (Rodrigues)."""
    x, y, z = axis
    k = jnp.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return jnp.eye(3) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


@struct.dataclass
class Capsules:
    """Link capsules as world-frame segments: a (n, 3), b (n, 3), radius (n,)."""

    a: jax.Array
    b: jax.Array
    radius: jax.Array


@dataclasses.dataclass(frozen=True, eq=False)
class Chain:
    """The static description of the arm's kinematic tree (numpy constants,
    closed over by the compiled code, never traced)."""

    body_parent: tuple[int, ...]
    body_pos: np.ndarray
    body_rot: np.ndarray
    # per body: the hinge joint's qpos index, or -1 for a welded body
    body_qadr: tuple[int, ...]
    # bodies whose pose the task needs: ancestors of the site and of capsules
    body_in_arm: tuple[bool, ...]
    joint_axis: np.ndarray
    joint_pos: np.ndarray
    site_body: int
    site_pos: np.ndarray
    capsule_body: tuple[int, ...]
    capsule_center: np.ndarray
    capsule_axis: np.ndarray
    capsule_half: np.ndarray
    capsule_radius: np.ndarray

    @property
    def nbody(self) -> int:
        return len(self.body_parent)

    def body_poses(self, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
        """World positions (nbody, 3) and rotations (nbody, 3, 3); body 0 is the world."""
        pos = [jnp.zeros(3)]
        rot = [jnp.eye(3)]
        for b in range(1, self.nbody):
            if not self.body_in_arm[b]:
                pos.append(pos[0])
                rot.append(rot[0])
                continue
            p, r = pos[self.body_parent[b]], rot[self.body_parent[b]]
            p = p + r @ self.body_pos[b]
            r = r @ self.body_rot[b]
            j = self.body_qadr[b]
            if j >= 0:
                rj = _axis_angle(self.joint_axis[b], qpos[j])
                anchor = self.joint_pos[b]
                p = p + r @ (anchor - rj @ anchor)
                r = r @ rj
            pos.append(p)
            rot.append(r)
        return jnp.stack(pos), jnp.stack(rot)

    def ee_pos(self, qpos: jax.Array) -> jax.Array:
        pos, rot = self.body_poses(qpos)
        return pos[self.site_body] + rot[self.site_body] @ self.site_pos

    def ee_jacobian(self, qpos: jax.Array) -> jax.Array:
        """d ee_pos / d qpos, (3, nq)."""
        return jax.jacfwd(self.ee_pos)(qpos)

    def capsules(self, qpos: jax.Array) -> Capsules:
        return self.ee_and_capsules(qpos)[1]

    def ee_and_capsules(self, qpos: jax.Array) -> tuple[jax.Array, Capsules]:
        """Both at once, sharing one pass over the chain."""
        pos, rot = self.body_poses(qpos)
        ee = pos[self.site_body] + rot[self.site_body] @ self.site_pos
        idx = np.asarray(self.capsule_body, dtype=np.int32)
        p, r = pos[idx], rot[idx]
        center = p + jnp.einsum("nij,nj->ni", r, self.capsule_center)
        half = jnp.einsum("nij,nj->ni", r, self.capsule_axis) * self.capsule_half[:, None]
        radius = jnp.asarray(self.capsule_radius, dtype=jnp.float32)
        return ee, Capsules(a=center - half, b=center + half, radius=radius)


COLLISION_GROUP = 3


def chain_from_model(
    model: mujoco.MjModel, site: str = "ee_site", collision_group: int = COLLISION_GROUP
) -> Chain:
    """Reads the serial chain, the end-effector site and the link capsules.

    Only hinge joints (one per body at most) are supported; mocap bodies are
    not part of the chain and are left out of it.
    """
    site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if site_id < 0:
        raise ValueError(f"model has no site named {site!r}")
    nbody = model.nbody
    qadr = [-1] * nbody
    axis = np.zeros((nbody, 3))
    jpos = np.zeros((nbody, 3))
    for j in range(model.njnt):
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(f"joint {j} is not a hinge; only hinge arms are supported")
        b = model.jnt_bodyid[j]
        if qadr[b] >= 0:
            raise ValueError(f"body {b} has more than one joint; not a serial arm")
        qadr[b] = int(model.jnt_qposadr[j])
        axis[b] = model.jnt_axis[j]
        jpos[b] = model.jnt_pos[j]
    rot = np.stack([_quat_to_mat(model.body_quat[b]) for b in range(nbody)])

    caps = [
        g
        for g in range(model.ngeom)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
        and model.geom_group[g] == collision_group
        and model.body_mocapid[model.geom_bodyid[g]] < 0
        and model.geom_bodyid[g] > 0
    ]
    cap_axis = np.stack([_quat_to_mat(model.geom_quat[g])[:, 2] for g in caps]) if caps else np.zeros((0, 3))
    parent = [int(p) for p in model.body_parentid]
    in_arm = [False] * nbody
    for b in [int(model.site_bodyid[site_id])] + [int(model.geom_bodyid[g]) for g in caps]:
        while b > 0 and not in_arm[b]:
            in_arm[b] = True
            b = parent[b]
    return Chain(
        body_in_arm=tuple(in_arm),
        body_parent=tuple(int(p) for p in model.body_parentid),
        body_pos=np.array(model.body_pos),
        body_rot=rot,
        body_qadr=tuple(qadr),
        joint_axis=axis,
        joint_pos=jpos,
        site_body=int(model.site_bodyid[site_id]),
        site_pos=np.array(model.site_pos[site_id]),
        capsule_body=tuple(int(model.geom_bodyid[g]) for g in caps),
        capsule_center=np.array(model.geom_pos[caps]).reshape(-1, 3),
        capsule_axis=cap_axis,
        capsule_half=np.array(model.geom_size[caps, 1]),
        capsule_radius=np.array(model.geom_size[caps, 0]),
    )
