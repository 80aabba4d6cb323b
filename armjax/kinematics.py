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

from armjax import clearance
from armjax.scalars import add as _add, axis_angle as _axis_angle, cos_sin_once, mm as _mm, mul as _mul, mv as _mv


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=np.float64))
    return m.reshape(3, 3)


# Poses are kept as nested lists of scalars (armjax.scalars): a principal-axis
# joint costs a handful of multiplies instead of batched 3×3 GEMMs.
Mat = list  # 3×3 as [[a, b, c], ...] of scalars (traced or constant floats)


def _const(m: np.ndarray) -> Mat:
    return [[float(x) for x in row] for row in np.asarray(m, dtype=np.float64)]


def _stack_vec(v: list) -> jax.Array:
    return jnp.stack([jnp.asarray(x, jnp.float32) for x in v])


def _stack_mat(m: Mat) -> jax.Array:
    return jnp.stack([_stack_vec(row) for row in m])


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

    def _poses(self, qpos: jax.Array, shared: bool = True) -> tuple[list, list]:
        """Per body: world position (3 scalars) and rotation (3×3 scalars).

        `shared`: the joints' sin and cos computed once for all the poses'
        entries (`cos_sin_once`; reverse-mode autodiff only), else in each.
        """
        pos: list = [[0.0, 0.0, 0.0]]
        rot: list = [_const(np.eye(3))]
        joints = [self.body_qadr[b] for b in range(1, self.nbody) if self.body_in_arm[b] and self.body_qadr[b] >= 0]
        angles = [qpos[j] for j in joints]
        cos_sin = dict(zip(joints, cos_sin_once(angles) if shared else [(jnp.cos(a), jnp.sin(a)) for a in angles]))
        for b in range(1, self.nbody):
            if not self.body_in_arm[b]:
                pos.append(pos[0])
                rot.append(rot[0])
                continue
            p, r = pos[self.body_parent[b]], rot[self.body_parent[b]]
            p = [_add(pi, di) for pi, di in zip(p, _mv(r, [float(x) for x in self.body_pos[b]]))]
            r = _mm(r, _const(self.body_rot[b]))
            j = self.body_qadr[b]
            if j >= 0:
                rj = _axis_angle(self.joint_axis[b], qpos[j], cos_sin[j])
                anchor = [float(x) for x in self.joint_pos[b]]
                if any(anchor):
                    shift = [_add(a, _mul(-1.0, x)) for a, x in zip(anchor, _mv(rj, anchor))]
                    p = [_add(pi, di) for pi, di in zip(p, _mv(r, shift))]
                r = _mm(r, rj)
            pos.append(p)
            rot.append(r)
        return pos, rot

    def body_poses(self, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
        """World positions (nbody, 3) and rotations (nbody, 3, 3); body 0 is the world."""
        pos, rot = self._poses(qpos)
        return jnp.stack([_stack_vec(p) for p in pos]), jnp.stack([_stack_mat(r) for r in rot])

    def _point(self, pos: list, rot: list, body: int, local: np.ndarray) -> list:
        off = _mv(rot[body], [float(x) for x in local])
        return [_add(p, o) for p, o in zip(pos[body], off)]

    def ee_pos(self, qpos: jax.Array) -> jax.Array:
        """The end-effector site's world position (3,); differentiable in both modes."""
        pos, rot = self._poses(qpos, shared=False)
        return _stack_vec(self._point(pos, rot, self.site_body, self.site_pos))

    def ee_jacobian(self, qpos: jax.Array) -> jax.Array:
        """d ee_pos / d qpos, (3, nq)."""
        return jax.jacfwd(self.ee_pos)(qpos)

    def capsules(self, qpos: jax.Array) -> Capsules:
        return self.ee_and_capsules(qpos)[1]

    def ee_and_capsules(self, qpos: jax.Array) -> tuple[jax.Array, Capsules]:
        """Both at once, sharing one pass over the chain."""
        pos, rot = self._poses(qpos)
        # XLA:CPU fuses the chain into each consumer of the poses and evaluates
        # it once per consumer; with the barrier it fuses more cheaply (it drops
        # the barrier itself late): env step -15 % (1024 arms), -23 % (4096)
        leaves, tree = jax.tree.flatten((pos, rot))
        traced = jax.lax.optimization_barrier([l for l in leaves if not isinstance(l, float)])
        it = iter(traced)
        pos, rot = jax.tree.unflatten(tree, [l if isinstance(l, float) else next(it) for l in leaves])
        ee = _stack_vec(self._point(pos, rot, self.site_body, self.site_pos))
        a, b = [], []
        for i, body in enumerate(self.capsule_body):
            half = self.capsule_axis[i] * self.capsule_half[i]
            a.append(_stack_vec(self._point(pos, rot, body, self.capsule_center[i] - half)))
            b.append(_stack_vec(self._point(pos, rot, body, self.capsule_center[i] + half)))
        radius = jnp.asarray(self.capsule_radius, dtype=jnp.float32)
        return ee, Capsules(a=jnp.stack(a), b=jnp.stack(b), radius=radius)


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


# ------------------------------------------------------------ NumPy twin
def _homogeneous(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, pos
    return t


def _hinge_terms(axis: np.ndarray, anchor: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(E0, E1, E2): a hinge about `axis` through `anchor` by angle θ is the
    4×4 transform E0 + sin θ E1 + (1 - cos θ) E2 (Rodrigues: R = I + sin θ K
    + (1 - cos θ) K², and the anchor stays put: translation (I - R) anchor)."""
    x, y, z = (float(v) for v in axis)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    e1, e2 = np.zeros((4, 4)), np.zeros((4, 4))
    e1[:3, :3], e1[:3, 3] = k, -k @ anchor
    e2[:3, :3], e2[:3, 3] = k @ k, -(k @ k) @ anchor
    return np.eye(4), e1, e2


@dataclasses.dataclass(frozen=True, eq=False)
class NumpyChain:
    """`Chain.ee_and_capsules` without JAX (float64), for the robot side (the
    safety checker, the task model). Built once from a `Chain`'s constants:
    each hinge is one 4×4 transform linear in (sin θ, cos θ), welded bodies are
    folded into the constants, and `armjax.clearance.chain_points` (compiled)
    runs the chain for a batch of configurations in a few microseconds."""

    angle_index: np.ndarray  # (2 joints,) qpos index of each hinge, twice: sin θ, then sin(θ + π/2) = cos θ
    angle_shift: np.ndarray  # (2 joints,) 0, then π/2
    joint_parent: np.ndarray  # (joints,) per hinge: the hinge whose frame it hangs from, -1 the world
    constant: np.ndarray  # (joints, 4, 4): each hinge's transform is constant + (sin, cos) @ linear
    linear: np.ndarray  # (joints, 2, 16)
    frame_points: np.ndarray  # (joints + 1, m, 4): homogeneous points per frame (the world first), zero-padded
    point_slot: np.ndarray  # (points,) where each point lands in the flattened (frames × m) result
    radius: np.ndarray  # (capsules,)

    @classmethod
    def from_chain(cls, chain: Chain) -> "NumpyChain":
        frame, offset = {0: -1}, {0: np.eye(4)}  # per body: hinge frame and the fixed transform from it
        qadr, parents, terms = [], [], []
        for b in range(1, chain.nbody):
            if not chain.body_in_arm[b]:
                continue
            p = chain.body_parent[b]
            fixed = offset[p] @ _homogeneous(chain.body_rot[b], chain.body_pos[b])
            if chain.body_qadr[b] < 0:
                frame[b], offset[b] = frame[p], fixed
                continue
            terms.append([fixed @ e for e in _hinge_terms(chain.joint_axis[b], chain.joint_pos[b])])
            qadr.append(chain.body_qadr[b])
            parents.append(frame[p])
            frame[b], offset[b] = len(qadr) - 1, np.eye(4)
        terms = np.asarray(terms, np.float64).reshape(-1, 3, 4, 4)
        n = len(chain.capsule_body)
        half = chain.capsule_axis * chain.capsule_half[:, None]
        bodies = list(chain.capsule_body) * 2 + [chain.site_body]
        local = list(chain.capsule_center - half) + list(chain.capsule_center + half) + [chain.site_pos]
        return cls(angle_index=np.asarray(qadr * 2, np.intp), angle_shift=np.repeat([0.0, np.pi / 2], len(qadr)),
                   joint_parent=np.asarray(parents, np.intp),
                   # E0 + sin E1 + (1 - cos) E2 = (E0 + E2) + sin E1 - cos E2
                   constant=terms[:, 0] + terms[:, 2],
                   linear=np.stack([terms[:, 1], -terms[:, 2]], axis=1).reshape(-1, 2, 16),
                   **_by_frame([frame[b] + 1 for b in bodies],
                               [offset[b] @ np.append(p, 1.0) for b, p in zip(bodies, local)], len(qadr) + 1),
                   radius=np.asarray(chain.capsule_radius, np.float64).reshape(n))

    @property
    def kernel_args(self) -> tuple:
        """The constants `clearance.chain_points` takes after q, in its order."""
        return (self.angle_index, self.angle_shift, self.joint_parent, self.constant, self.linear,
                self.frame_points, self.point_slot)

    def points_world(self, qpos: np.ndarray) -> np.ndarray:
        """(..., points, 3) at `qpos` (..., nq): the capsules' starts a0 ... a(n-1), their
        ends b0 ... b(n-1), then the site."""
        q = np.asarray(qpos, np.float64)
        flat = clearance.chain_points(np.ascontiguousarray(q.reshape(-1, q.shape[-1])), self.angle_index,
                                      self.angle_shift, self.joint_parent, self.constant, self.linear,
                                      self.frame_points, self.point_slot)
        return flat.reshape(q.shape[:-1] + flat.shape[1:])

    def ee_and_capsules(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(end effector (..., 3), capsule starts a (..., n, 3), ends b (..., n, 3)), as `Chain.ee_and_capsules`."""
        pts, n = self.points_world(qpos), len(self.radius)
        return pts[..., -1, :], pts[..., :n, :], pts[..., n:2 * n, :]



def _by_frame(frames: list[int], points: list[np.ndarray], count: int) -> dict[str, np.ndarray]:
    """The points grouped per frame, zero-padded to the fullest frame, and
    where each lands in the flattened (frames × m) product."""
    m = max(frames.count(f) for f in range(count))
    grouped, slot, used = np.zeros((count, m, 4)), [], [0] * count
    for f, p in zip(frames, points):
        grouped[f, used[f]] = p
        slot.append(f * m + used[f])
        used[f] += 1
    return {"frame_points": grouped, "point_slot": np.asarray(slot, np.intp)}
