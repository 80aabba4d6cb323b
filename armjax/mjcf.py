"""URDF -> MJCF conversion for 6-axis arms, plus loading of the bundled models.

MuJoCo's own URDF compiler does the kinematic translation (body frames are
the URDF link frames, joint axes are kept). This module then completes the
model for learning: stiff position servos whose gains come from the arm's
own gravity load and inertia, armature and damping, analytic collision
capsules (geom group 3), an end-effector site and a ``home`` keyframe.

CLI::

    python -m armjax.mjcf convert mjcf/aubo_i5.urdf -o mjcf/aubo_i5.xml
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import mujoco
import numpy as np

__all__ = [
    "MJCF_DIR",
    "URDFError",
    "convert_urdf",
    "load_model",
    "main",
]

MJCF_DIR: Path = Path(__file__).resolve().parents[1] / "mjcf"

TIMESTEP = 0.004
CAPSULE_GROUP = 3
VISUAL_GROUP = 1

_MOVABLE = ("revolute", "continuous", "prismatic")
_SUPPORTED = _MOVABLE + ("fixed",)
_DEFAULT_RADIUS = 0.05


class URDFError(ValueError):
    """The input is not a URDF this converter can handle."""


# --------------------------------------------------------------------------
# URDF reading and validation (plain xml.etree, before MuJoCo sees the file)
# --------------------------------------------------------------------------


@dataclass
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    xyz: np.ndarray
    rpy: np.ndarray
    axis: np.ndarray
    lower: float | None = None
    upper: float | None = None
    effort: float | None = None
    velocity: float | None = None
    damping: float | None = None

    @property
    def movable(self) -> bool:
        return self.type in _MOVABLE

    def origin(self) -> np.ndarray:
        return _transform(self.xyz, self.rpy)


@dataclass
class _Link:
    name: str
    com: np.ndarray
    radius: float | None  # from the URDF collision/visual primitives


@dataclass
class _Chain:
    name: str
    root: str
    joints: list[_Joint]  # movable joints, root to tip
    links: dict[str, _Link]
    # For each movable joint's child link: transform to the next movable
    # link's frame (or to the tool frame for the last one).
    to_next: list[np.ndarray]
    home: dict[str, float] = field(default_factory=dict)


def _floats(text: str | None, n: int, default: float, what: str) -> np.ndarray:
    if text is None:
        return np.full(n, default)
    try:
        vals = [float(v) for v in text.split()]
    except ValueError:
        raise URDFError(f"{what}: expected {n} numbers, got {text!r}") from None
    if len(vals) != n:
        raise URDFError(f"{what}: expected {n} numbers, got {text!r}")
    return np.array(vals)


def _opt_float(el: ET.Element | None, attr: str) -> float | None:
    if el is None or el.get(attr) is None:
        return None
    try:
        return float(el.get(attr))
    except ValueError:
        raise URDFError(f"attribute {attr}={el.get(attr)!r} is not a number") from None


def _rot(rpy: np.ndarray) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p),
                              math.sin(p), math.cos(y), math.sin(y))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _transform(xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = _rot(rpy)
    t[:3, 3] = xyz
    return t


def _primitive_radius(geom: ET.Element) -> float | None:
    for child in geom:
        if child.tag in ("cylinder", "sphere", "capsule"):
            return _opt_float(child, "radius")
        if child.tag == "box":
            size = sorted(_floats(child.get("size"), 3, 0.0, "box size"))
            return 0.5 * size[1]  # the capsule follows the longest side
    return None


def _parse_link(el: ET.Element) -> _Link:
    inertial = el.find("inertial")
    com = np.zeros(3)
    if inertial is not None and inertial.find("origin") is not None:
        com = _floats(inertial.find("origin").get("xyz"), 3, 0.0, "inertial origin")
    radius = None
    for kind in ("collision", "visual"):  # collision shapes describe the hull better
        radii = [r for g in el.findall(kind) if (gg := g.find("geometry")) is not None
                 and (r := _primitive_radius(gg)) is not None]
        if radii:
            radius = max(radii)
            break
    return _Link(el.get("name", ""), com, radius)


def _parse_joint(el: ET.Element) -> _Joint:
    name = el.get("name")
    if not name:
        raise URDFError("a <joint> has no name")
    jtype = el.get("type", "")
    if jtype not in _SUPPORTED:
        raise URDFError(f"joint {name!r} has unsupported type {jtype!r} "
                        f"(supported: {', '.join(_SUPPORTED)})")
    parent, child = el.find("parent"), el.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise URDFError(f"joint {name!r} lacks <parent link> or <child link>")
    origin = el.find("origin")
    xyz = _floats(origin.get("xyz") if origin is not None else None, 3, 0.0, f"joint {name} xyz")
    rpy = _floats(origin.get("rpy") if origin is not None else None, 3, 0.0, f"joint {name} rpy")
    axis_el = el.find("axis")
    axis = _floats(axis_el.get("xyz") if axis_el is not None else None, 3, 0.0,
                   f"joint {name} axis")
    if axis_el is None:
        axis = np.array([1.0, 0.0, 0.0])  # URDF default
    if jtype in _MOVABLE:
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise URDFError(f"joint {name!r} has a zero axis")
        axis = axis / norm
    limit = el.find("limit")
    dyn = el.find("dynamics")
    j = _Joint(name, jtype, parent.get("link"), child.get("link"), xyz, rpy, axis,
               lower=_opt_float(limit, "lower"), upper=_opt_float(limit, "upper"),
               effort=_opt_float(limit, "effort"), velocity=_opt_float(limit, "velocity"),
               damping=_opt_float(dyn, "damping"))
    if jtype in ("revolute", "prismatic"):
        if j.lower is None or j.upper is None or j.lower >= j.upper:
            raise URDFError(f"joint {name!r} ({jtype}) needs <limit lower < upper>")
    return j


def _read_urdf(path: Path) -> tuple[ET.Element, _Chain]:
    if not path.is_file():
        raise URDFError(f"URDF file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise URDFError(f"{path} is not a URDF: not well-formed XML ({exc})") from None
    if root.tag != "robot":
        raise URDFError(f"{path} is not a URDF: root element is <{root.tag}>, "
                        "expected <robot>")
    try:
        return root, _build_chain(root)
    except URDFError as exc:
        raise URDFError(f"{path}: {exc}") from None


def _build_chain(root: ET.Element) -> _Chain:
    links = {el.get("name", ""): _parse_link(el) for el in root.findall("link")}
    if not links:
        raise URDFError("no <link> elements")
    joints = [_parse_joint(el) for el in root.findall("joint")]
    for j in joints:
        for ln in (j.parent, j.child):
            if ln not in links:
                raise URDFError(f"joint {j.name!r} refers to unknown link {ln!r}")

    parent_of: dict[str, _Joint] = {}
    children: dict[str, list[_Joint]] = {name: [] for name in links}
    for j in joints:
        if j.child in parent_of:
            raise URDFError(f"not a serial chain: link {j.child!r} has two parents "
                            f"({parent_of[j.child].name!r}, {j.name!r})")
        parent_of[j.child] = j
        children[j.parent].append(j)
    roots = [name for name in links if name not in parent_of]
    if len(roots) != 1:
        detail = ", ".join(repr(r) for r in roots) if roots else "none (the joints form a loop)"
        raise URDFError(f"not a serial chain: expected one root link, found {detail}")
    if not any(j.movable for j in joints):
        raise URDFError("no movable joints (revolute, continuous or prismatic)")

    def has_movable(link: str) -> bool:
        return any(j.movable or has_movable(j.child) for j in children[link])

    # Walk the unique branch that carries movable joints; side branches made
    # only of fixed joints (sensor/tool frames) are tolerated.
    chain: list[_Joint] = []
    link = roots[0]
    path_tf = np.eye(4)
    to_next: list[np.ndarray] = []
    while True:
        live = [j for j in children[link] if j.movable or has_movable(j.child)]
        if len(live) > 1:
            raise URDFError(f"not a serial chain: link {link!r} branches into "
                            + " and ".join(repr(j.name) for j in live))
        if not live:
            break
        j = live[0]
        path_tf = path_tf @ j.origin()
        if j.movable:
            if chain:
                to_next.append(path_tf)
            chain.append(j)
            path_tf = np.eye(4)
        link = j.child
    to_next.append(path_tf @ _tool_frame(link, children))

    home: dict[str, float] = {}
    for gs in root.findall("group_state"):
        if gs.get("name") == "home":
            for je in gs.findall("joint"):
                v = _opt_float(je, "value")
                if je.get("name") and v is not None:
                    home[je.get("name")] = v
    return _Chain(root.get("name", "robot"), roots[0], chain, links, to_next, home)


def _tool_frame(link: str, children: dict[str, list[_Joint]]) -> np.ndarray:
    """Deepest fixed frame below the last movable link (tool0/flange), if any."""
    best, best_depth = np.eye(4), 0

    def visit(ln: str, tf: np.ndarray, depth: int) -> None:
        nonlocal best, best_depth
        if depth > best_depth:
            best, best_depth = tf, depth
        for j in children[ln]:
            visit(j.child, tf @ j.origin(), depth + 1)

    visit(link, np.eye(4), 0)
    return best


# --------------------------------------------------------------------------
# Model completion
# --------------------------------------------------------------------------


def _round_sig(x: float, sig: int = 3, up: bool = True) -> float:
    """Round to `sig` significant digits (upwards by default).

    Derived values are rounded so the emitted XML does not depend on the
    last bits of the sampling arithmetic, and stays readable.
    """
    if x == 0 or not math.isfinite(x):
        return float(x)
    e = math.floor(math.log10(abs(x))) - sig + 1
    scaled = x / 10.0**e
    scaled = math.ceil(scaled - 1e-9) if up else round(scaled)
    return float(f"{scaled * 10.0**e:.{sig}g}")


def _per_joint(value: float | Sequence[float] | None, n: int, what: str) -> list[float] | None:
    if value is None:
        return None
    if isinstance(value, (int, float)):
        return [float(value)] * n
    vals = [float(v) for v in value]
    if len(vals) != n:
        raise ValueError(f"{what}: expected {n} values, got {len(vals)}")
    return vals


def _quat_z_to(v: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) rotating +z onto direction v."""
    v = v / np.linalg.norm(v)
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, v))
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, v)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def _mat_to_quat(r: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, r.reshape(-1))
    return q


def _clean(v: np.ndarray, nd: int = 9) -> list[float]:
    # Drop float noise such as 6.1e-17 that would otherwise leak into the XML.
    return [float(x) + 0.0 for x in np.round(v, nd)]


def _capsule(link: _Link, joint: _Joint, seg_end: np.ndarray,
             radius: float) -> tuple[list[float], list[float], list[float]]:
    """Capsule (pos, quat, size) in the link frame, from its origin to seg_end."""
    length = float(np.linalg.norm(seg_end))
    if length > 0.25 * radius:
        pos = 0.5 * seg_end
        quat = _quat_z_to(seg_end)
        half = 0.5 * length
    else:
        # No segment (e.g. the flange link): wrap the joint axis around the
        # link's mass instead.
        along = float(np.dot(link.com, joint.axis))
        pos = joint.axis * along
        quat = _quat_z_to(joint.axis)
        half = max(abs(along), 0.25 * radius)
    return _clean(pos), _clean(quat), [radius, round(half, 9)]


@dataclass
class _Gains:
    kp: list[float]
    kv: list[float]
    armature: list[float]
    damping: list[float]
    force: list[float]
    max_gravity: list[float]


def _sample_configs(ranges: np.ndarray, n: int, seed: int, home: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(seed)
    qs = rng.uniform(ranges[:, 0], ranges[:, 1], size=(n, len(ranges)))
    return np.vstack([home[None], qs])


def _design_gains(model: mujoco.MjModel, site_id: int, qs: np.ndarray,
                  base_armature: np.ndarray, effort: np.ndarray, velocity: np.ndarray,
                  urdf_damping: list[float | None], ee_budget: float,
                  timestep: float, control_period: float = 0.02, sat_angle: float = 0.05,
                  max_omega_dt: float = 1.0) -> _Gains:
    n = model.nv
    data = mujoco.MjData(model)
    tau = np.zeros((len(qs), n))
    jac_norm = np.zeros((len(qs), n))
    jacs = np.zeros((len(qs), 3, n))
    mdiag = np.zeros((len(qs), n))
    mfull = np.zeros((n, n))
    for s, q in enumerate(qs):
        data.qpos[:] = q
        data.qvel[:] = 0
        mujoco.mj_forward(model, data)
        tau[s] = data.qfrc_bias  # zero velocity: pure gravity load
        mujoco.mj_jacSite(model, data, jacs[s], None, site_id)
        jac_norm[s] = np.linalg.norm(jacs[s], axis=0)
        mujoco.mj_fullM(model, data, mfull)
        mdiag[s] = np.diag(mfull)
    tau_max = np.abs(tau).max(axis=0)

    # Static deflection of joint i is tau_i/kp_i and moves the EE by at most
    # |J_i| tau_i/kp_i. Minimising sum(kp) under sum(a_i/kp_i) <= budget gives
    # kp_i proportional to sqrt(a_i); then rescale to the sampled worst case.
    a = tau_max * jac_norm.max(axis=0)
    sa = np.sqrt(a)
    kp = sa * sa.sum() / ee_budget if sa.sum() > 0 else np.zeros(n)
    if kp.any():
        safe = np.where(kp > 0, kp, np.inf)
        worst = max(float(np.linalg.norm(jacs[s] @ (tau[s] / safe))) for s in range(len(qs)))
        if worst > 0:
            kp *= worst / ee_budget
    # A floor so joints with little gravity load (joint 1, wrist) still servo
    # crisply: full rated torque at sat_angle of error.
    kp = np.maximum(kp, effort / sat_angle)
    kp = np.array([_round_sig(k) for k in kp])

    # The position servo's stiffness is explicit under implicitfast, so keep
    # omega*dt bounded at the lightest configuration by adding rotor inertia.
    link_inertia = mdiag.min(axis=0) - base_armature
    needed = kp * (timestep / max_omega_dt) ** 2 - link_inertia
    armature = np.array([_round_sig(x) for x in np.maximum(base_armature, needed)])
    m_max = mdiag.max(axis=0) - base_armature + armature
    # Critical damping at the heaviest configuration: over-damped elsewhere,
    # never oscillatory (damping is integrated implicitly, so this is safe).
    kv = np.array([_round_sig(2.0 * math.sqrt(k * m)) for k, m in zip(kp, m_max)])

    damping = []
    for i in range(n):
        if urdf_damping[i] is not None:
            damping.append(float(urdf_damping[i]))
        elif velocity[i] > 0:
            # Rated torque is used up by friction at rated speed, so a
            # saturated servo cruises near the URDF velocity limit instead
            # of whipping around (MuJoCo has no joint velocity limits).
            damping.append(_round_sig(effort[i] / velocity[i]))
        else:
            damping.append(_round_sig(0.1 * effort[i]))
    # The force limit must not bind while the servo tracks a target moving at
    # the velocity limit (what the joint-increment actions command): at the
    # limit MuJoCo C drops a clamped actuator's velocity derivative from
    # implicitfast and MJX keeps it, so saturated servos would make the two
    # backends integrate differently. Hence room for the servo and joint
    # damping at rated speed, a full control period's target step, and twice
    # the worst gravity load; never less than the URDF rating.
    force = [
        _round_sig(max(e, 1.5 * (kv[i] + damping[i]) * velocity[i]
                       + 2.0 * kp[i] * velocity[i] * control_period + 2.0 * tau_max[i]))
        for i, e in enumerate(effort)
    ]
    return _Gains(list(kp), list(kv), list(armature), damping, force,
                  [float(t) for t in tau_max])


def _prepared_urdf_text(root: ET.Element) -> str:
    """The URDF as MuJoCo should read it: keep visuals, no meshes, no extras."""
    root = _copy(root)
    for el in list(root):
        if el.tag in ("mujoco", "group_state", "gazebo", "transmission"):
            root.remove(el)
    for link in root.findall("link"):
        for kind in ("visual", "collision"):
            for g in link.findall(kind):
                geom = g.find("geometry")
                # Collision primitives are replaced by the group-3 capsules;
                # meshes would need package:// resolution and are not used.
                if kind == "collision" or geom is None or geom.find("mesh") is not None:
                    link.remove(g)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", discardvisual="false", fusestatic="true")
    return ET.tostring(root, encoding="unicode")


def _copy(el: ET.Element) -> ET.Element:
    return ET.fromstring(ET.tostring(el))


def convert_urdf(
    urdf_path: str | Path,
    *,
    kp: float | Sequence[float] | None = None,
    kv: float | Sequence[float] | None = None,
    armature: float | Sequence[float] | None = None,
    damping: float | Sequence[float] | None = None,
    force_limit: float | Sequence[float] | None = None,
    capsule_radius: float | Sequence[float] | None = None,
    home: Sequence[float] | None = None,
    ee_offset: Sequence[float] | None = None,
    ee_error_budget: float = 1e-3,
    timestep: float = TIMESTEP,
    n_samples: int = 256,
    seed: int = 0,
) -> str:
    """Convert a serial-chain URDF into learning-ready MJCF text.

    Every per-joint argument left as None is derived from the model (see
    `_design_gains`). `home` defaults to the URDF's ``<group_state name="home">``
    if present, else zeros clipped into the joint ranges. `ee_offset` is the
    EE site position in the last link frame; by default the deepest fixed
    frame below the last link (e.g. tool0), else the link origin.
    `ee_error_budget` is the target worst-case static EE sag under gravity (m).
    The result is deterministic for a given input.
    """
    path = Path(urdf_path)
    root, chain = _read_urdf(path)
    n = len(chain.joints)
    names = [j.name for j in chain.joints]

    try:
        spec = mujoco.MjSpec.from_string(_prepared_urdf_text(root))
    except Exception as exc:  # MuJoCo reports its own parse errors
        raise URDFError(f"{path}: MuJoCo cannot read this URDF: {exc}") from None
    spec.modelname = chain.name
    spec.compiler.degree = False
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    ranges = np.zeros((n, 2))
    limited = []
    for i, j in enumerate(chain.joints):
        if j.type == "continuous":
            ranges[i] = (-math.pi, math.pi)
            limited.append(False)
        else:
            ranges[i] = (j.lower, j.upper)
            limited.append(True)

    if home is None:
        q_home = np.array([chain.home.get(nm, 0.0) for nm in names])
    else:
        q_home = np.array([float(v) for v in home])
        if q_home.shape != (n,):
            raise ValueError(f"home: expected {n} values, got {q_home.size}")
    q_home = np.clip(q_home, ranges[:, 0], ranges[:, 1])

    # Visual geoms keep their look but never collide.
    for g in spec.geoms:
        g.contype = 0
        g.conaffinity = 0
        g.group = VISUAL_GROUP
        g.density = 0
        g.rgba = [0.72, 0.74, 0.78, 1.0]

    # Collision capsules, one per moving link.
    radii = _per_joint(capsule_radius, n, "capsule_radius")
    to_next = [tf.copy() for tf in chain.to_next]
    if ee_offset is not None:
        to_next[-1] = np.eye(4)
        to_next[-1][:3, 3] = _floats(" ".join(map(str, ee_offset)), 3, 0.0, "ee_offset")
    for i, j in enumerate(chain.joints):
        body = spec.body(j.child)
        if body is None:
            raise URDFError(f"{path}: MuJoCo dropped link {j.child!r}")
        link = chain.links[j.child]
        r = radii[i] if radii else (link.radius or _DEFAULT_RADIUS)
        pos, quat, size = _capsule(link, j, to_next[i][:3, 3], r)
        body.add_geom(name=f"{j.child}_capsule", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      size=[size[0], size[1], 0.0], pos=pos, quat=quat,
                      group=CAPSULE_GROUP, contype=0, conaffinity=0, density=0,
                      rgba=[0.2, 0.6, 0.9, 0.3])

    tool = to_next[-1]
    last = spec.body(chain.joints[-1].child)
    last.add_site(name="ee_site", pos=_clean(tool[:3, 3]), quat=_clean(_mat_to_quat(tool[:3, :3])),
                  size=[0.01, 0.0, 0.0], rgba=[1.0, 0.5, 0.0, 1.0], group=2)

    effort = np.array([j.effort if j.effort else 0.0 for j in chain.joints])
    if not effort.any():
        effort = np.full(n, 10.0)  # unknown ratings: only the gravity margin counts
    velocity = np.array([j.velocity if j.velocity else 0.0 for j in chain.joints])
    base_arm = _per_joint(armature, n, "armature")
    if base_arm is None:
        # Reflected rotor inertia grows with the drive size.
        base_arm = [_round_sig(min(max(1e-3 * e, 0.005), 0.5)) for e in effort]

    for i, j in enumerate(chain.joints):
        js = spec.joint(j.name)
        js.armature = base_arm[i]
        js.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        js.actfrcrange = [0.0, 0.0]
        js.limited = mujoco.mjtLimited.mjLIMITED_TRUE if limited[i] else mujoco.mjtLimited.mjLIMITED_FALSE
        if not limited[i]:
            js.range = [0.0, 0.0]

    try:
        model = spec.compile()
    except Exception as exc:
        raise URDFError(f"{path}: MuJoCo cannot compile this URDF: {exc}") from None
    if model.nq != n or model.nv != n:
        raise URDFError(f"{path}: expected {n} degrees of freedom, MuJoCo made {model.nv}")
    # MuJoCo numbers joints depth-first, which for a serial chain is our order.
    mj_names = [model.joint(k).name for k in range(model.njnt)]
    if mj_names != names:
        raise URDFError(f"{path}: joint order mismatch {mj_names} vs {names}")

    gains = _design_gains(
        model, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee_site"),
        _sample_configs(ranges, n_samples, seed, q_home), np.array(base_arm),
        effort, velocity, [j.damping for j in chain.joints], ee_error_budget, timestep)
    kp_v = _per_joint(kp, n, "kp") or gains.kp
    kv_v = _per_joint(kv, n, "kv") or gains.kv
    arm_v = base_arm if armature is not None else gains.armature
    damp_v = _per_joint(damping, n, "damping") or gains.damping
    force_v = _per_joint(force_limit, n, "force_limit") or gains.force

    for i, j in enumerate(chain.joints):
        js = spec.joint(j.name)
        js.armature = arm_v[i]
        js.damping = [damp_v[i], 0.0, 0.0]
        act = spec.add_actuator(name=j.name, target=j.name,
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp_v[i], kv=kv_v[i])
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = list(ranges[i])
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-force_v[i], force_v[i]]

    home_q = _clean(q_home)
    spec.add_key(name="home", qpos=home_q, ctrl=home_q)

    try:
        spec.compile()
    except Exception as exc:
        raise URDFError(f"{path}: completed model does not compile: {exc}") from None
    header = (f"<!-- Generated by `python -m armjax.mjcf convert` from {path.name}. "
              "Do not edit; re-run the converter. -->\n")
    return header + spec.to_xml()


# --------------------------------------------------------------------------
# Loading bundled models
# --------------------------------------------------------------------------


def _mjcf_dir() -> Path:
    if not MJCF_DIR.is_dir():
        raise FileNotFoundError(
            f"MJCF folder not found at {MJCF_DIR}; armjax expects the repository's "
            "mjcf/ directory next to the armjax package")
    return MJCF_DIR


def load_model(name_or_path: str = "scene_reach") -> mujoco.MjModel:
    """Load a model by file name in MJCF_DIR (".xml" optional) or by path.

    A ``.urdf`` path is converted on the fly with default settings.
    """
    p = Path(name_or_path)
    candidates = [p]
    if not p.is_absolute() and len(p.parts) == 1:  # a bare name: look in MJCF_DIR first
        d = _mjcf_dir()
        candidates = [d / p, d / f"{p}.xml", p]
    for c in candidates:
        if c.is_file():
            if c.suffix == ".urdf":
                return mujoco.MjModel.from_xml_string(convert_urdf(c))
            return mujoco.MjModel.from_xml_path(str(c))
    raise FileNotFoundError(f"no model {name_or_path!r}; looked at "
                            + ", ".join(str(c) for c in candidates))


# --------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m armjax.mjcf",
                                     description="URDF to MJCF conversion for armjax.")
    sub = parser.add_subparsers(dest="command", required=True)
    conv = sub.add_parser("convert", help="convert a URDF into MJCF")
    conv.add_argument("urdf", type=Path)
    conv.add_argument("-o", "--output", type=Path,
                      help="output .xml (default: print to stdout)")
    conv.add_argument("--home", type=float, nargs="+", help="home joint angles")
    args = parser.parse_args(argv)

    try:
        xml = convert_urdf(args.urdf, home=args.home)
    except (URDFError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.output is None:
        sys.stdout.write(xml)
    else:
        args.output.write_text(xml)
        print(f"wrote {args.output}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
