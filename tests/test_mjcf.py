"""Tests for the URDF -> MJCF converter and the bundled models."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from armjax.mjcf import MJCF_DIR, load_model
from armjax.urdf import ConvertConfig, URDFError, convert_urdf

REPO = Path(__file__).resolve().parents[1]
AUBO_URDF = REPO / "mjcf" / "aubo_i5.urdf"
UR_URDF = REPO / "tests" / "urdf" / "ur5e_like.urdf"
# (urdf, link whose frame is the EE site frame)
ARMS = {"aubo_i5": (AUBO_URDF, "wrist3_link"), "ur5e_like": (UR_URDF, "tool0")}


@pytest.fixture(scope="module", params=sorted(ARMS))
def arm(request) -> tuple[str, mujoco.MjModel]:
    urdf, _ = ARMS[request.param]
    return request.param, mujoco.MjModel.from_xml_string(convert_urdf(urdf))


def _site(model: mujoco.MjModel) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee_site")


# ----------------------------------------------------------------- reproduce


def test_committed_xml_is_reproduced() -> None:
    assert convert_urdf(AUBO_URDF) == (MJCF_DIR / "aubo_i5.xml").read_text()


def test_cli_writes_same_xml(tmp_path: Path) -> None:
    out = tmp_path / "a.xml"
    res = subprocess.run([sys.executable, "-m", "armjax", "mjcf", "convert", str(AUBO_URDF),
                          "-o", str(out)], cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert out.read_text() == (MJCF_DIR / "aubo_i5.xml").read_text()


def test_config_settings_reach_the_model() -> None:
    home = [0.1, -0.2, 0.3, 0.0, 0.5, -0.1]
    cfg = ConvertConfig(kp=500.0, force_limit=[100.0, 110, 120, 130, 140, 150], home=home,
                        timestep=0.002)
    model = mujoco.MjModel.from_xml_string(convert_urdf(UR_URDF, cfg))
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], 500.0)
    np.testing.assert_allclose(model.actuator_forcerange[:, 1], [100, 110, 120, 130, 140, 150])
    np.testing.assert_allclose(model.key("home").qpos, home)
    assert model.opt.timestep == pytest.approx(0.002)
    assert convert_urdf(UR_URDF, ConvertConfig()) == convert_urdf(UR_URDF)
    with pytest.raises(ValueError, match="kv: expected 6 values, got 2"):
        convert_urdf(UR_URDF, ConvertConfig(kv=[1.0, 2.0]))


# ------------------------------------------------------- independent URDF FK


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def _urdf_fk(urdf: Path, tip: str, q: dict[str, float]) -> np.ndarray:
    """World pose of link `tip` by composing the URDF joint transforms."""
    joints = {j.find("child").get("link"): j for j in ET.parse(urdf).getroot().findall("joint")}
    path = []
    link = tip
    while link in joints:
        path.append(joints[link])
        link = joints[link].find("parent").get("link")
    t = np.eye(4)
    for j in reversed(path):
        o = j.find("origin")
        step = np.eye(4)
        step[:3, :3] = _rpy(*map(float, o.get("rpy", "0 0 0").split()))
        step[:3, 3] = [float(v) for v in o.get("xyz", "0 0 0").split()]
        t = t @ step
        if j.get("type") != "fixed":
            motion = np.eye(4)
            axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
            motion[:3, :3] = _axis_angle(axis, q[j.get("name")])
            t = t @ motion
    return t


@pytest.mark.parametrize("name", sorted(ARMS))
def test_fk_matches_urdf(name: str) -> None:
    urdf, tip = ARMS[name]
    model = mujoco.MjModel.from_xml_string(convert_urdf(urdf))
    data = mujoco.MjData(model)
    names = [model.joint(i).name for i in range(model.njnt)]
    rng = np.random.default_rng(42)
    for _ in range(24):
        q = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        ref = _urdf_fk(urdf, tip, dict(zip(names, q)))
        np.testing.assert_allclose(data.site_xpos[_site(model)], ref[:3, 3], atol=1e-3)
        # orientation too, so the last joint (on the flange axis) is covered
        np.testing.assert_allclose(data.site_xmat[_site(model)].reshape(3, 3), ref[:3, :3],
                                   atol=1e-6)


def test_aubo_home_pose() -> None:
    model = mujoco.MjModel.from_xml_string(convert_urdf(AUBO_URDF))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    ee = data.site_xpos[_site(model)]
    assert 0.4 < ee[0] < 0.6 and 0.3 < ee[2] < 0.5
    assert data.site_xmat[_site(model)].reshape(3, 3)[2, 1] < -0.99  # flange faces down
    np.testing.assert_allclose(data.ctrl, data.qpos)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, _site(model))
    assert np.linalg.svd(np.vstack([jacp, jacr]), compute_uv=False).min() > 0.05  # not singular


# ------------------------------------------------------- servo and stability


def test_model_options(arm) -> None:
    _, model = arm
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.timestep == pytest.approx(0.004)
    assert model.nq == model.nv == model.nu == 6
    jnt = model.actuator_trnid[:, 0]
    np.testing.assert_array_equal(model.actuator_ctrlrange, model.jnt_range[jnt])
    for i in range(model.nu):
        assert model.actuator(i).name == model.joint(jnt[i]).name
    assert (model.dof_armature > 0).all() and (model.dof_damping > 0).all()


def test_gravity_hold_error_and_stability(arm) -> None:
    _, model = arm
    data = mujoco.MjData(model)
    sid = _site(model)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(12):
        q = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        mujoco.mj_resetData(model, data)
        data.qpos[:] = q
        data.ctrl[:] = q
        mujoco.mj_kinematics(model, data)
        ref = data.site_xpos[sid].copy()
        vmax = 0.0
        for _ in range(500):  # 2 s
            mujoco.mj_step(model, data)
            vmax = max(vmax, float(np.abs(data.qvel).max()))
        assert np.isfinite(data.qpos).all()
        assert vmax < 0.5
        assert np.abs(data.qvel).max() < 1e-3  # settled, no limit cycle
        mujoco.mj_kinematics(model, data)
        worst = max(worst, float(np.linalg.norm(data.site_xpos[sid] - ref)))
    assert worst < 5e-3


def test_step_responses_converge(arm) -> None:
    _, model = arm
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    mujoco.mj_resetDataKeyframe(model, data, 0)
    for _ in range(4):
        target = rng.uniform(0.5 * lo, 0.5 * hi)
        data.ctrl[:] = target
        for _ in range(750):  # 3 s
            mujoco.mj_step(model, data)
        assert np.isfinite(data.qpos).all()
        np.testing.assert_allclose(data.qpos, target, atol=5e-3)
        assert np.abs(data.qvel).max() < 1e-3


def test_velocity_limited_targets_never_saturate(arm) -> None:
    """Targets moved by at most velocity limit × control period per 0.02 s
    (what the environment's actions do) are tracked without hitting the force
    limits, where MuJoCo C and MJX would integrate differently."""
    _, model = arm
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    step = 0.02 * np.array([3.14, 3.14, 3.14, 2.6, 2.6, 2.6])[: model.nu]
    rng = np.random.default_rng(0)
    limit = model.actuator_forcerange[:, 1]
    worst = 0.0
    for t in range(1000):
        a = rng.uniform(-1, 1, model.nu) if t < 500 else np.sign(np.sin(t / 7 + np.arange(model.nu)))
        data.ctrl[:] = np.clip(data.ctrl + a * step, 0.9 * model.jnt_range[:, 0], 0.9 * model.jnt_range[:, 1])
        for _ in range(5):
            mujoco.mj_step(model, data)
            worst = max(worst, float(np.max(np.abs(data.actuator_force) / limit)))
    assert np.isfinite(data.qpos).all()
    assert worst < 0.9


# ------------------------------------------------------------------ capsules


def _segment_distance(a0, a1, b0, b1, n: int = 41) -> float:
    s = np.linspace(0, 1, n)[:, None]
    pa = a0 + s * (a1 - a0)
    pb = b0 + s * (b1 - b0)
    return float(np.linalg.norm(pa[:, None] - pb[None], axis=-1).min())


def test_capsules(arm) -> None:
    _, model = arm
    caps = [g for g in range(model.ngeom) if model.geom_group[g] == 3]
    assert len(caps) == 6
    moving = {int(model.jnt_bodyid[j]) for j in range(model.njnt)}
    assert {int(model.geom_bodyid[g]) for g in caps} == moving
    for g in range(model.ngeom):
        assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0
    for g in caps:
        assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
        assert model.geom_size[g, 0] > 0 and model.geom_size[g, 1] > 0

    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_kinematics(model, data)
    seg = {}
    for g in caps:
        axis = data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g, 1]
        seg[g] = (data.geom_xpos[g] - axis, data.geom_xpos[g] + axis, model.geom_size[g, 0])
    order = sorted(caps, key=lambda g: model.geom_bodyid[g])
    for i, ga in enumerate(order):
        for gb in order[i + 2:]:  # non-adjacent links
            a0, a1, ra = seg[ga]
            b0, b1, rb = seg[gb]
            assert _segment_distance(a0, a1, b0, b1) > ra + rb - 0.01


def test_ee_site_on_last_link(arm) -> None:
    _, model = arm
    sid = _site(model)
    last = int(model.jnt_bodyid[model.njnt - 1])
    assert model.site_bodyid[sid] == last


# ---------------------------------------------------------------- bad input


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


_LINK = '<link name="{}"/>'
_REV = ('<joint name="{0}" type="revolute"><parent link="{1}"/><child link="{2}"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>')

BAD = {
    "not_xml": ("this is <not xml", "not well-formed XML"),
    "wrong_root": ("<mujoco><worldbody/></mujoco>", "root element is <mujoco>"),
    "no_movable": ('<robot name="r">' + _LINK.format("a") + _LINK.format("b")
                   + '<joint name="f" type="fixed"><parent link="a"/><child link="b"/></joint>'
                   "</robot>", "no movable joints"),
    "branching": ('<robot name="r">' + "".join(_LINK.format(n) for n in "abc")
                  + _REV.format("j1", "a", "b") + _REV.format("j2", "a", "c") + "</robot>",
                  "not a serial chain: link 'a' branches"),
    "two_roots": ('<robot name="r">' + "".join(_LINK.format(n) for n in "abc")
                  + _REV.format("j1", "a", "b") + "</robot>",
                  "not a serial chain: expected one root link, found 'a', 'c'"),
    "two_parents": ('<robot name="r">' + "".join(_LINK.format(n) for n in "abc")
                    + _REV.format("j1", "a", "c") + _REV.format("j2", "b", "c") + "</robot>",
                    "link 'c' has two parents"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_urdf_raises(tmp_path: Path, case: str) -> None:
    text, expected = BAD[case]
    path = _write(tmp_path, f"{case}.urdf", text)
    with pytest.raises(URDFError) as info:
        convert_urdf(path)
    assert expected in str(info.value)
    assert isinstance(info.value, ValueError)


def test_missing_file_raises(tmp_path: Path) -> None:
    path = tmp_path / "nope.urdf"
    with pytest.raises(URDFError, match="not found") as info:
        convert_urdf(path)
    assert str(path) in str(info.value)


def test_cli_bad_input_exits_2(tmp_path: Path) -> None:
    path = _write(tmp_path, "branch.urdf", BAD["branching"][0])
    res = subprocess.run([sys.executable, "-m", "armjax", "mjcf", "convert", str(path)],
                         cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a serial chain" in lines[0]
    assert "Traceback" not in res.stderr


# -------------------------------------------------------------------- scene


def test_scene_reach() -> None:
    model = load_model("scene_reach")
    assert model.nq == model.nv == model.nu == 6
    for name in ("target", "obstacle_0", "obstacle_1", "obstacle_2"):
        assert model.body_mocapid[model.body(name).id] >= 0, name
    for k in range(3):
        for shape in ("sphere", "capsule"):
            g = model.geom(f"obstacle_{k}_{shape}")
            assert g.contype[0] == 0 and g.conaffinity[0] == 0 and g.group[0] == 2
    tgt = model.geom(model.body("target").geomadr[0])
    assert tgt.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE and tgt.size[0] == pytest.approx(0.02)
    assert model.camera("front").id >= 0
    assert _site(model) >= 0
    caps = [g for g in range(model.ngeom) if model.geom_group[g] == 3
            and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    assert len(caps) >= 6
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    assert data.site_xpos[_site(model)][2] > 0.2
    assert (data.mocap_pos[1:, 2] < -5).all()  # obstacles parked out of sight


def test_load_model_names_and_paths() -> None:
    a = load_model("aubo_i5")
    b = load_model("aubo_i5.xml")
    c = load_model(str(MJCF_DIR / "aubo_i5.xml"))
    assert a.nq == b.nq == c.nq == 6
    assert load_model(str(UR_URDF)).nu == 6
    with pytest.raises(FileNotFoundError, match="no_such_model"):
        load_model("no_such_model")
