"""The arm a task runs: a shipped one by name, or a user's URDF or MJCF.

    env.robot=aubo_i5            mjcf/aubo_i5.xml (shipped: `shipped()`)
    env.robot=path/to/arm.urdf   converted at first use (armjax.urdf), cached by content
    env.robot=path/to/arm.xml    used as it is

(`python train.py robot=<name or path>` sets `env.robot`.) The arm is placed
in the task's scene (`mjcf/<scene>.xml`: the table, the target and the
obstacle slots) by pointing the scene's include at the arm's file; the
user's file is never edited. What the tasks need of an arm is read off the
model: its position servos, the `ee_site` site, the collision capsules
(geom group 3), the `home` keyframe and, where the converter recorded the
URDF's, the joint velocity limits. Its allowed-collision matrix is the one
stored beside the arm's file, else computed once and stored there
(`armjax.self_collision`). `report(model)` describes an arm.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import mujoco
import numpy as np

from armjax import kinematics, mjcf, urdf
from armjax.physics import prepare_model
from armjax.physics.chain import supports
from armjax.self_collision.generate import compute_acm, save_acm
from armjax.self_collision.matrix import ACM, check_acm
from armjax.self_collision.stored import acm_path, load_acm

DEFAULT = "aubo_i5"
# the include line of a scene that the arm's file replaces
_INCLUDE = '<include file="aubo_i5.xml"/>'


def cache_dir() -> Path:
    """Where converted arms and assembled scenes are kept ($ARMJAX_ROBOT_CACHE moves it)."""
    return Path(os.environ.get("ARMJAX_ROBOT_CACHE", "~/.cache/armjax/robots")).expanduser()


def shipped() -> tuple[str, ...]:
    """The arms in mjcf/: a URDF with its converted MJCF beside it."""
    return tuple(sorted(p.stem for p in mjcf.MJCF_DIR.glob("*.urdf") if p.with_suffix(".xml").is_file()))


def _digest(*paths: Path) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def arm_file(robot: str) -> Path:
    """The MJCF of `robot`: a shipped arm's, a user's MJCF, or a user's URDF converted (cached)."""
    if robot in shipped():
        return mjcf.MJCF_DIR / f"{robot}.xml"
    path = Path(robot).expanduser()
    if path.suffix not in (".urdf", ".xml"):
        raise ValueError(f"env.robot={robot!r}: choose a shipped arm ({', '.join(shipped())}) "
                         "or a path to a .urdf or .xml file")
    if not path.is_file():
        raise FileNotFoundError(f"env.robot={robot!r}: no such file")
    if path.suffix == ".xml":
        return path.resolve()
    out = cache_dir() / f"{path.stem}-{_digest(path)}" / f"{path.stem}.xml"
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        text = urdf.convert_urdf(path)
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, out)  # a second process converting the same file writes the same text
    return out


def scene_model(robot: str = DEFAULT, scene: str = "scene_reach") -> mujoco.MjModel:
    """The task's scene with `robot` in it."""
    if robot == DEFAULT:
        return mjcf.load_model(scene)
    arm = arm_file(robot)
    template = mjcf.MJCF_DIR / f"{scene}.xml"
    text = template.read_text()
    if _INCLUDE not in text:
        raise ValueError(f"env.scene={scene!r}: {template} has no {_INCLUDE} for the arm to replace")
    out = cache_dir() / "scenes" / f"{scene}-{arm.stem}-{_digest(template, arm)}.xml"
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text.replace(_INCLUDE, f'<include file="{arm}"/>'))
        os.replace(tmp, out)
    try:
        return mujoco.MjModel.from_xml_path(str(out))
    except ValueError as e:
        raise ValueError(f"env.robot={robot!r}: the scene with this arm does not compile: {e}") from None


def velocity_limits(model: mujoco.MjModel) -> tuple[float, ...] | None:
    """The joint velocity limits (rad/s) the converter recorded from the URDF, if any."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, urdf.VELOCITY_LIMITS)
    if i < 0:
        return None
    start, size = model.numeric_adr[i], model.numeric_size[i]
    return tuple(float(v) for v in model.numeric_data[start:start + size])


def acm(robot: str, model: mujoco.MjModel, samples: int = 100_000) -> ACM:
    """The arm's allowed-collision matrix: stored beside its file, else computed and stored there
    (in the cache for a user's arm whose own folder is not writable)."""
    path = acm_path(arm_file(robot) if robot != DEFAULT else DEFAULT)
    if not path.is_file() and not os.access(path.parent, os.W_OK):
        path = cache_dir() / f"{path.stem}-{_digest(arm_file(robot))}.json"
    if path.is_file():
        stored = load_acm(path)
        check_acm(stored, model)
        return stored
    computed = compute_acm(model, samples=samples)
    save_acm(computed, path)
    return computed


def report(robot: str, model: mujoco.MjModel, checked: ACM, velocity: tuple[float, ...]) -> str:
    """What armjax reads off an arm, as text: joints, limits, masses, capsules,
    the self-collision pairs it checks, its reach, and whether `chain` simulates it."""
    chain = kinematics.chain_from_model(model)
    joints = model.actuator_trnid[:, 0]
    reach = max(float(np.linalg.norm(np.asarray(chain.ee_pos(q))))
                for q in (np.zeros(model.nq), model.key_qpos[0] if model.nkey else model.qpos0))
    lines = [f"arm {robot}: {len(joints)} joints, reach {reach:.2f} m from the base, "
             f"{sum(model.body_mass[b] for b in set(chain.capsule_body)):.1f} kg of links"]
    for i, j in enumerate(joints):
        lo, hi = model.jnt_range[j]
        body = model.jnt_bodyid[j]
        lines.append(f"  {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j):<20s} [{lo:+.2f}, {hi:+.2f}] rad"
                     f"  {velocity[i]:.2f} rad/s  {model.body_mass[body]:.2f} kg")
    caps = [g for g in range(model.ngeom) if model.geom_group[g] == kinematics.COLLISION_GROUP
            and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    radii = ", ".join(f"{model.geom_size[g][0] * 100:.1f}" for g in caps)
    lines.append(f"  collision capsules: {len(caps)} (radii {radii} cm)")
    lines.append(f"  self-collision: {len(checked.pairs)} of {len(checked.all_pairs)} link pairs checked")
    reason = supports(prepare_model(model, constraints=False))
    lines.append("  physics=chain: simulates it" if reason is None else f"  physics=chain: no ({reason}); auto "
                 "uses mujoco on a CPU, mjx on a GPU")
    return "\n".join(lines)
