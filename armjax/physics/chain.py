"""Physics backend `chain`: the smooth dynamics of a serial arm, in pure JAX.

MuJoCo's step for the arm, written out for the one kind of model the tasks
use, so that the compiled program needs no host call (unlike `mujoco`) and
none of MJX's general machinery (contacts, sparse trees, solver loops):

- a serial chain of hinge (or slide) joints, one per body, each at its
  body's origin; welded bodies (in the chain or on a side branch) add their
  mass, static and mocap bodies off the chain are ignored;
- mass matrix (composite rigid bodies, plus armature) and bias forces
  (gravity, Coriolis, centrifugal: recursive Newton-Euler), both in one
  world-aligned frame at the arm's base, where every joint's motion is one
  constant-size spatial vector;
- `general` actuators on joints with fixed gain and affine (or no) bias, i.e.
  position / velocity servos and motors, ctrl and force clamped as MuJoCo
  clamps them; joint damping and springs;
- the implicitfast integrator: damping and the actuators' velocity terms go
  into the matrix (an actuator whose force is clamped contributes none, as in
  MuJoCo), Coriolis derivatives do not; semi-implicit Euler;
- float32 (the default) or float64, and reverse-mode autodiff (`jax.grad`)
  through a step; forward mode (`jax.jvp`) is not defined
  (see `armjax.scalars.computed_once`).

Everything else MuJoCo can do (contacts, constraints, tendons, other
integrators, ...) is refused with `ChainUnsupported`; `supports(model)`
says why without raising, so a caller may fall back to another backend.

Every quantity is a Python list of scalars and each formula is written out
term by term, with the model's constant zeros (principal axes, identity
rotations) dropped at trace time: under `vmap` each scalar is one (N,) array,
so XLA sees a few fused elementwise loops over the batch instead of batches
of tiny matrix products and solves. The per-arm model fields of domain
randomization (`MODEL_FIELDS`) are inputs; everything else is read from the
MjModel at construction.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from armjax.physics.base import MODEL_FIELDS, check_fields
from armjax.scalars import (
    Scalar,
    Vec,
    floats as _floats,
    is_const as _is,
    mul as _mul,
    add as _add,
    neg as _neg,
    sub as _sub,
    dot as _dot,
    vadd as _vadd,
    scale as _scale,
    cross as _cross,
    mv as _mv,
    mm as _mm,
    axis_angle as _axis_angle,
    computed_once as _computed_once,
    cos_sin_once as _cos_sin_once,
)

_DSBL = mujoco.mjtDisableBit
_ENBL = mujoco.mjtEnableBit
_JNT = mujoco.mjtJoint
# enable flags that leave the smooth dynamics as they are
_HARMLESS_ENABLE = ("mjENBL_ENERGY", "mjENBL_FWDINV", "mjENBL_INVDISCRETE", "mjENBL_OVERRIDE")


class ChainUnsupported(ValueError):
    """The model uses a feature the `chain` backend does not compute."""


# ---------------------------------------------------------------------------
# what the backend accepts


def supports(model: mujoco.MjModel) -> str | None:
    """None when `chain` computes `model` exactly as MuJoCo would, else the reason.

    Check the model as the backend receives it: after `prepare_model`.
    """
    for check in (_check_options, _check_constraints, _check_joints, _check_actuators, _check_elements):
        reason = check(model)
        if reason:
            return reason
    return None


def _disabled(model: mujoco.MjModel, flag: mujoco.mjtDisableBit) -> bool:
    return bool(model.opt.disableflags & flag)


def _check_options(m: mujoco.MjModel) -> str | None:
    if m.opt.integrator != int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST):
        return f"integrator {mujoco.mjtIntegrator(m.opt.integrator).name}: only implicitfast is implemented"
    if _disabled(m, _DSBL.mjDSBL_ACTUATION):
        return "actuation disabled (mjDSBL_ACTUATION)"
    harmless = sum(int(getattr(_ENBL, n)) for n in _HARMLESS_ENABLE if hasattr(_ENBL, n))
    if m.opt.enableflags & ~harmless:
        names = [n for n, f in _ENBL.__members__.items() if m.opt.enableflags & ~harmless & int(f)]
        return f"enable flag(s) {names}"
    if m.opt.density > 0 or m.opt.viscosity > 0:
        return "fluid forces (opt.density / opt.viscosity > 0)"
    if any(m.opt.disableactuator >> int(g) & 1 for g in m.actuator_group if 0 <= g < 31):
        return "actuators disabled by group (opt.disableactuator)"
    return None


def _check_constraints(m: mujoco.MjModel) -> str | None:
    if _disabled(m, _DSBL.mjDSBL_CONSTRAINT):
        return None  # then no constraint force of any kind acts
    if not _disabled(m, _DSBL.mjDSBL_CONTACT):
        return "contacts are on (set mjDSBL_CONTACT or mjDSBL_CONSTRAINT; prepare_model does)"
    if not _disabled(m, _DSBL.mjDSBL_LIMIT) and m.jnt_limited.any():
        return "joint limits are enforced (constraints on: prepare_model(constraints=False) sets mjDSBL_CONSTRAINT)"
    if not _disabled(m, _DSBL.mjDSBL_EQUALITY) and m.neq:
        return f"equality constraints: {m.neq}"
    if not _disabled(m, _DSBL.mjDSBL_FRICTIONLOSS) and (m.dof_frictionloss > 0).any():
        return "joint frictionloss (a constraint)"
    return None


def _nonzero(m: mujoco.MjModel, field: str) -> bool:
    # fields of newer MuJoCo versions are absent from older ones
    value = getattr(m, field, None)
    return value is not None and bool(np.any(np.asarray(value) != 0))


def _check_elements(m: mujoco.MjModel) -> str | None:
    counts = {"tendons": m.ntendon, "flexes": m.nflex, "plugins": m.nplugin, "actuator activations (na)": m.na}
    for what, n in counts.items():
        if n:
            return f"{what}: {n}"
    fields = {
        "body_gravcomp": "gravity compensation", "jnt_actfrclimited": "joint-level actuator force limits",
        "dof_dampingpoly": "polynomial damping", "jnt_stiffnesspoly": "polynomial stiffness",
        "actuator_damping": "actuator damping", "actuator_armature": "actuator armature",
        "actuator_delay": "actuator delay",
    }
    for field, what in fields.items():
        if _nonzero(m, field):
            return f"{what} ({field})"
    return None


def _check_joints(m: mujoco.MjModel) -> str | None:
    if m.njnt == 0:
        return "no joints"
    for j in range(m.njnt):
        kind = _JNT(m.jnt_type[j])
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or str(j)
        if kind not in (_JNT.mjJNT_HINGE, _JNT.mjJNT_SLIDE):
            return f"joint {name!r} is a {kind.name[6:].lower()} joint: only hinge and slide joints"
        if kind == _JNT.mjJNT_HINGE and np.any(m.jnt_pos[j] != 0):
            return f"joint {name!r} is not at its body's origin (jnt_pos={m.jnt_pos[j].tolist()})"
    if (m.body_jntnum > 1).any():
        return f"body {int(np.argmax(m.body_jntnum > 1))} has several joints"
    if any(m.dof_parentid[i] != i - 1 for i in range(m.nv)):
        return "a kinematic tree, not a serial chain (dof_parentid is not 0, 1, 2, ...)"
    b = int(m.body_parentid[m.dof_bodyid[0]])
    while b:
        if m.body_mocapid[b] >= 0:
            return f"the chain hangs from body {b}, a mocap body"
        b = int(m.body_parentid[b])
    return None


def _check_actuators(m: mujoco.MjModel) -> str | None:
    trn = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))
    affine = (int(mujoco.mjtBias.mjBIAS_NONE), int(mujoco.mjtBias.mjBIAS_AFFINE))
    for i in range(m.nu):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or str(i)
        checks = {
            "transmission": (int(m.actuator_trntype[i]) in trn, "a joint"),
            "dynamics": (m.actuator_dyntype[i] == int(mujoco.mjtDyn.mjDYN_NONE), "none"),
            "gain": (m.actuator_gaintype[i] == int(mujoco.mjtGain.mjGAIN_FIXED), "fixed"),
            "bias": (int(m.actuator_biastype[i]) in affine, "none or affine"),
            "plugin": (m.actuator_plugin[i] < 0, "none"),
        }
        for what, (ok, allowed) in checks.items():
            if not ok:
                return f"actuator {name!r}: {what} type not supported (only {allowed})"
        for field in ("actuator_ctrlnum", "actuator_outnum"):
            if getattr(m, field, np.ones(m.nu))[i] != 1:
                return f"actuator {name!r}: {field} != 1"
    return None


# ---------------------------------------------------------------------------
# the model, read once


@dataclasses.dataclass(frozen=True, eq=False)
class _Chain:
    """The constants of the dynamics (Python floats, never traced)."""

    nv: int
    timestep: float
    base_acc: tuple  # spatial acceleration of the world: (0, -gravity)
    # per dof, base to tip: slide (else hinge), axis in the body frame, qpos0
    dof_slide: tuple
    dof_axis: tuple
    qpos0: tuple
    # per moving body, parents first: (body, parent body, pos, rot, its dof or -1, level)
    bodies: tuple
    root_pose: tuple  # (pos, rot) of the static body the chain hangs from, relative to the base
    ipos: dict  # body -> COM in the body frame
    irot: dict  # body -> principal axes in the body frame
    stiffness: tuple  # per dof, 0 where none or springs are off
    qpos_spring: tuple
    damper: bool
    # per actuator
    act_dof: tuple
    act_gear: tuple
    act_bias: tuple  # has an affine bias
    ctrlrange: tuple  # (lo, hi) or None
    forcerange: tuple


def _mat(quat: np.ndarray) -> tuple:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, np.float64))
    return _floats(out.reshape(3, 3))


def _bodies(m: mujoco.MjModel) -> tuple:
    """The moving bodies in tree order: those below the first joint's body."""
    root = int(m.dof_bodyid[0])
    level = {root: 0}
    out = []
    for b in range(root, m.nbody):
        parent = int(m.body_parentid[b])
        if b != root and parent not in level:
            continue
        dof = int(m.body_dofadr[b]) if m.body_dofnum[b] else -1
        level[b] = dof if dof >= 0 else level[parent]
        out.append((b, parent, _floats(m.body_pos[b]), _mat(m.body_quat[b]), dof, level[b]))
    return tuple(out)


def _root_pose(m: mujoco.MjModel) -> tuple[tuple, tuple]:
    """(pos, rot) of the static body the chain hangs from, relative to the base.

    The base (the first joint's body origin at qpos0) is the origin of the
    frame the dynamics work in: positions stay small, so float32 loses little.
    """
    data = mujoco.MjData(m)
    mujoco.mj_kinematics(m, data)
    root = int(m.dof_bodyid[0])
    parent = int(m.body_parentid[root])
    return _floats(data.xpos[parent] - data.xpos[root]), _floats(data.xmat[parent].reshape(3, 3))


def _actuators(m: mujoco.MjModel, clampctrl: bool) -> dict:
    dof = [int(m.jnt_dofadr[m.actuator_trnid[i, 0]]) for i in range(m.nu)]
    ctrl = [_floats(m.actuator_ctrlrange[i]) if m.actuator_ctrllimited[i] and clampctrl else None
            for i in range(m.nu)]
    force = [_floats(m.actuator_forcerange[i]) if m.actuator_forcelimited[i] else None for i in range(m.nu)]
    return dict(
        act_dof=tuple(dof),
        act_gear=tuple(float(m.actuator_gear[i, 0]) for i in range(m.nu)),
        act_bias=tuple(bool(m.actuator_biastype[i] == int(mujoco.mjtBias.mjBIAS_AFFINE)) for i in range(m.nu)),
        ctrlrange=tuple(ctrl),
        forcerange=tuple(force),
    )


def _read(m: mujoco.MjModel) -> _Chain:
    """The constants of the dynamics."""
    gravity = np.zeros(3) if _disabled(m, _DSBL.mjDSBL_GRAVITY) else -np.asarray(m.opt.gravity)
    dof_jnt = [int(m.dof_jntid[i]) for i in range(m.nv)]
    springs = not _disabled(m, _DSBL.mjDSBL_SPRING)
    bodies = _bodies(m)
    return _Chain(
        nv=m.nv,
        timestep=float(m.opt.timestep),
        base_acc=(0.0, 0.0, 0.0) + _floats(gravity),
        dof_slide=tuple(bool(m.jnt_type[j] == int(_JNT.mjJNT_SLIDE)) for j in dof_jnt),
        dof_axis=tuple(_floats(m.jnt_axis[j]) for j in dof_jnt),
        qpos0=tuple(float(m.qpos0[m.jnt_qposadr[j]]) for j in dof_jnt),
        bodies=bodies,
        root_pose=_root_pose(m),
        ipos={b[0]: _floats(m.body_ipos[b[0]]) for b in bodies},
        irot={b[0]: _mat(m.body_iquat[b[0]]) for b in bodies},
        stiffness=tuple(float(m.jnt_stiffness[j]) if springs else 0.0 for j in dof_jnt),
        qpos_spring=tuple(float(m.qpos_spring[m.jnt_qposadr[j]]) for j in dof_jnt),
        damper=not _disabled(m, _DSBL.mjDSBL_DAMPER),
        **_actuators(m, clampctrl=not _disabled(m, _DSBL.mjDSBL_CLAMPCTRL)),
    )


# ---------------------------------------------------------------------------
# scalar algebra: floats are trace-time constants, zeros and ones vanish


# spatial vectors: (angular 3, linear 3) in the base frame; motion and force


def _cross_motion(v: Vec, u: Vec) -> Vec:
    w, lin = v[:3], v[3:]
    return _cross(w, u[:3]) + _vadd(_cross(w, u[3:]), _cross(lin, u[:3]))


def _cross_force(v: Vec, f: Vec) -> Vec:
    w, lin = v[:3], v[3:]
    return _vadd(_cross(w, f[:3]), _cross(lin, f[3:])) + _cross(w, f[3:])


def _symmetric(entry: Callable[[int, int], Scalar]) -> list:
    """The symmetric 3×3 of `entry(i, j)` for i <= j, each mirrored entry the
    same scalar: computed, and fenced (`computed_once`), once."""
    m = [[0.0] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            m[i][j] = m[j][i] = entry(i, j)
    return m


class _Inertia(NamedTuple):
    """A spatial inertia about the base: rotational (3×3), first moment m·c, mass."""

    rot: list
    moment: Vec
    mass: Scalar

    def plus(self, other: _Inertia) -> _Inertia:
        rot = _symmetric(lambda i, j: _add(self.rot[i][j], other.rot[i][j]))
        return _Inertia(rot, _vadd(self.moment, other.moment), _add(self.mass, other.mass))

    def times(self, v: Vec) -> Vec:
        """The momentum of motion `v`."""
        w, lin = v[:3], v[3:]
        ang = _vadd(_mv(self.rot, w), _cross(self.moment, lin))
        return ang + _vadd(_scale(lin, self.mass), _cross(w, self.moment))


_NO_INERTIA = _Inertia([[0.0] * 3 for _ in range(3)], [0.0] * 3, 0.0)


# ---------------------------------------------------------------------------
# the dynamics of one arm


def _kinematics(c: _Chain, q: Vec) -> tuple[dict, list]:
    """Per moving body its (pos, rot) in the base frame; per dof its motion vector."""
    poses = {}
    cdof = [None] * c.nv
    angles = [_sub(q[i], c.qpos0[i]) for i in range(c.nv)]
    hinges = [i for i in range(c.nv) if not c.dof_slide[i]]
    cos_sin = dict(zip(hinges, _cos_sin_once([angles[i] for i in hinges])))
    for body, parent, pos, rot, dof, _ in c.bodies:
        p, r = poses.get(parent, c.root_pose)
        p = _vadd(p, _mv(r, list(pos)))
        r = _mm(r, rot)
        if dof >= 0:
            angle = angles[dof]
            axis = _mv(r, list(c.dof_axis[dof]))
            if c.dof_slide[dof]:
                p = _vadd(p, _scale(axis, angle))
                cdof[dof] = [0.0] * 3 + axis
            else:
                r = _mm(r, _axis_angle(c.dof_axis[dof], angle, cos_sin[dof]))
                cdof[dof] = axis + _cross(p, axis)
        poses[body] = (p, r)
    return poses, cdof


def _body_inertia(c: _Chain, body: int, pose: tuple, mass: Scalar, diag: Vec) -> _Inertia:
    """The body's spatial inertia about the base (parallel axes)."""
    p, r = pose
    com = _vadd(p, _mv(r, list(c.ipos[body])))
    axes = _mm(r, c.irot[body])
    mc = _scale(com, mass)
    cc = _dot(com, mc)

    def entry(i: int, j: int) -> Scalar:
        rot = _add(*(_mul(_mul(axes[i][k], axes[j][k]), diag[k]) for k in range(3)))
        return _add(rot, _sub(cc if i == j else 0.0, _mul(mc[i], com[j])))

    return _Inertia(_symmetric(entry), mc, mass)


def _level_inertias(c: _Chain, poses: dict, f: dict) -> list[_Inertia]:
    """Per dof, the summed inertia of the bodies it is the last dof to move."""
    out = [_NO_INERTIA] * c.nv
    for body, _, _, _, _, level in c.bodies:
        out[level] = out[level].plus(_body_inertia(c, body, poses[body], f["body_mass"][body],
                                                f["body_inertia"][body]))
    return out


def _mass_matrix(c: _Chain, cdof: list, levels: list[_Inertia], armature: Vec) -> list:
    """Composite rigid bodies: M[i][j] = cdof_j · (I of all bodies dof i moves) cdof_i."""
    m = [[0.0] * c.nv for _ in range(c.nv)]
    composite = _NO_INERTIA
    for i in reversed(range(c.nv)):
        composite = composite.plus(levels[i])
        force = composite.times(cdof[i])
        for j in range(i + 1):
            m[i][j] = m[j][i] = _dot(cdof[j], force)
        m[i][i] = _add(m[i][i], armature[i])
    return m


def _bias(c: _Chain, cdof: list, levels: list[_Inertia], qd: Vec) -> Vec:
    """Recursive Newton-Euler at zero acceleration: MuJoCo's qfrc_bias."""
    vel, acc = [0.0] * 6, list(c.base_acc)
    forces = []
    for k in range(c.nv):
        acc = _vadd(acc, _scale(_cross_motion(vel, cdof[k]), qd[k]))
        vel = _vadd(vel, _scale(cdof[k], qd[k]))
        forces.append(_vadd(levels[k].times(acc), _cross_force(vel, levels[k].times(vel))))
    out, total = [0.0] * c.nv, [0.0] * 6
    for k in reversed(range(c.nv)):
        total = _vadd(total, forces[k])
        out[k] = _dot(cdof[k], total)
    return out


def _actuation(c: _Chain, q: Vec, qd: Vec, drive: Vec, f: dict) -> tuple[Vec, Vec]:
    """(joint forces of the actuators, their d force / d qvel per dof).

    `drive`: gain·ctrl + biasprm[0] per actuator. A clamped force does not
    change with velocity: MuJoCo leaves such an actuator out of the implicit
    matrix, and so does this.
    """
    qfrc, deriv = [0.0] * c.nv, [0.0] * c.nv
    for i, dof in enumerate(c.act_dof):
        gear = c.act_gear[i]
        force, slope = drive[i], 0.0
        if c.act_bias[i]:
            b = f["actuator_biasprm"][i]
            force = _add(force, _mul(b[1], _mul(gear, q[dof])), _mul(b[2], _mul(gear, qd[dof])))
            slope = _mul(b[2], gear * gear)
        if c.forcerange[i] is not None:
            lo, hi = c.forcerange[i]
            if not _is(slope, 0.0):
                slope = jnp.where((force > lo) & (force < hi), slope, 0.0)
            force = jnp.clip(force, lo, hi)
        qfrc[dof] = _add(qfrc[dof], _mul(gear, force))
        deriv[dof] = _add(deriv[dof], slope)
    return qfrc, deriv


def _passive(c: _Chain, q: Vec, qd: Vec, f: dict) -> tuple[Vec, Vec]:
    """(damping and spring forces, their d force / d qvel per dof)."""
    damping = f["dof_damping"] if c.damper else [0.0] * c.nv
    spring = [_mul(k, _sub(x0, x)) for k, x, x0 in zip(c.stiffness, q, c.qpos_spring)]
    return [_sub(s, _mul(d, v)) for s, d, v in zip(spring, damping, qd)], [_neg(d) for d in damping]


def _ldl_solve(a: list, b: Vec) -> Vec:
    """x with a x = b for symmetric positive definite `a` (L D Lᵀ, unrolled)."""
    n = len(b)
    low = [[0.0] * n for _ in range(n)]  # L, unit diagonal
    diag, inv = [0.0] * n, [0.0] * n  # D and 1 / D
    for j in range(n):
        ld = [_mul(low[j][k], diag[k]) for k in range(j)]
        diag[j] = _sub(a[j][j], _dot(ld, low[j][:j]))
        inv[j] = 1.0 / diag[j]
        for i in range(j + 1, n):
            low[i][j] = _mul(_sub(a[i][j], _dot(ld, low[i][:j])), inv[j])
    y = []
    for i in range(n):
        y.append(_sub(b[i], _dot(low[i][:i], y)))
    x = [0.0] * n
    for i in reversed(range(n)):
        x[i] = _sub(_mul(y[i], inv[i]), _add(*(_mul(low[k][i], x[k]) for k in range(i + 1, n))))
    return x


def _drive(c: _Chain, ctrl: Vec, f: dict) -> Vec:
    """Per actuator the part of its force that the state does not change:
    gain·ctrl + biasprm[0], ctrl clamped, and all of it zero where any ctrl
    is bad (NaN or beyond 1e10), as MuJoCo does."""
    u = [x if r is None else jnp.clip(x, r[0], r[1]) for x, r in zip(ctrl, c.ctrlrange)]
    bad = jnp.zeros((), bool)
    for x in u:
        bad = bad | ~(jnp.abs(x) <= mujoco.mjMAXVAL)
    u = [jnp.where(bad, 0.0, x) for x in u]
    gain, bias = f["actuator_gainprm"], f["actuator_biasprm"]
    return [_add(_mul(gain[i][0], u[i]), bias[i][0] if c.act_bias[i] else 0.0) for i in range(len(u))]


def _substep(c: _Chain, q: Vec, qd: Vec, drive: Vec, f: dict) -> tuple[Vec, Vec]:
    """One implicitfast step: (M + h·D) qacc = forces - bias, D the velocity
    derivative of damping and actuators; then semi-implicit Euler."""
    cdof, levels = _motion_and_inertia(c, q, f)
    mat = _mass_matrix(c, cdof, levels, f["dof_armature"])
    bias = _bias(c, cdof, levels, qd)
    act, dact = _actuation(c, q, qd, drive, f)
    passive, dpassive = _passive(c, q, qd, f)
    h = c.timestep
    for i in range(c.nv):
        mat[i][i] = _sub(mat[i][i], _mul(h, _add(dact[i], dpassive[i])))
    rhs = [_sub(_add(a, p), b) for a, p, b in zip(act, passive, bias)]
    qacc = _ldl_solve(*_computed_once((mat, rhs)))
    qd = [_add(v, _mul(h, a)) for v, a in zip(qd, qacc)]
    return [_add(x, _mul(h, v)) for x, v in zip(q, qd)], qd


def _motion_and_inertia(c: _Chain, q: Vec, f: dict) -> tuple[list, list[_Inertia]]:
    """Per dof its motion vector and the inertia of the bodies it moves last."""
    poses, cdof = _computed_once(_kinematics(c, q))
    return cdof, _computed_once(_level_inertias(c, poses, f))


def _scalars(x: np.ndarray | jax.Array) -> list:
    """A (nested) list of the entries: floats for constants, traced scalars otherwise."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    return [_scalars(x[i]) if x.ndim > 1 else x[i] for i in range(x.shape[0])]


class ChainPhysics:
    """Physics backend `chain`: the arm's smooth dynamics written out in JAX."""

    name = "chain"
    host_calls = False

    def __init__(self, model: mujoco.MjModel, n_substeps: int, *, dtype: jax.typing.DTypeLike = jnp.float32):
        reason = supports(model)
        if reason:
            raise ChainUnsupported(f"physics=chain cannot simulate this model: {reason}")
        self.model = model
        self.n_substeps = n_substeps
        self.dtype = jnp.dtype(dtype)
        self._chain = _read(model)
        self._nominal = {k: np.array(getattr(model, k), np.float64) for k in MODEL_FIELDS}

    def _fields(self, model_fields: dict | None) -> dict:
        fields = check_fields(model_fields)
        return {k: _scalars(jnp.asarray(fields[k], self.dtype) if k in fields else v)
                for k, v in self._nominal.items()}

    def _vec(self, x: jax.Array, n: int) -> Vec:
        if self.dtype.itemsize == 8 and not jax.config.jax_enable_x64:
            raise ValueError("ChainPhysics(dtype=float64) needs jax_enable_x64 (e.g. `with jax.enable_x64(True):`)")
        x = jnp.asarray(x, self.dtype)
        if x.shape != (n,):
            raise ValueError(f"expected shape ({n},) for one arm, got {x.shape} (vmap over a batch)")
        return [x[i] for i in range(n)]

    def step(
        self,
        qpos: jax.Array,
        qvel: jax.Array,
        ctrl: jax.Array,
        model_fields: dict[str, jax.Array] | None = None,
    ) -> tuple[jax.Array, jax.Array]:
        c, f = self._chain, self._fields(model_fields)
        drive = _drive(c, self._vec(ctrl, self.model.nu), f)

        def substep(state, _):
            return tuple(map(tuple, _substep(c, *state, drive, f))), None

        state = (tuple(self._vec(qpos, c.nv)), tuple(self._vec(qvel, c.nv)))
        (q, qd), _ = jax.lax.scan(substep, state, None, length=self.n_substeps)
        return jnp.stack(q), jnp.stack(qd)

    def mass_matrix(self, qpos: jax.Array, fields: dict[str, jax.Array] | None = None) -> jax.Array:
        """(nv, nv) joint-space inertia with armature: MuJoCo's mj_fullM."""
        c, f = self._chain, self._fields(fields)
        cdof, levels = _motion_and_inertia(c, self._vec(qpos, c.nv), f)
        mat = _mass_matrix(c, cdof, levels, f["dof_armature"])
        return jnp.stack([jnp.stack([jnp.asarray(x, self.dtype) for x in row]) for row in mat])

    def bias(self, qpos: jax.Array, qvel: jax.Array, fields: dict[str, jax.Array] | None = None) -> jax.Array:
        """(nv,) gravity, Coriolis and centrifugal forces: MuJoCo's qfrc_bias."""
        c, f = self._chain, self._fields(fields)
        cdof, levels = _motion_and_inertia(c, self._vec(qpos, c.nv), f)
        out = _bias(c, cdof, levels, self._vec(qvel, c.nv))
        return jnp.stack([jnp.asarray(x, self.dtype) for x in out])
