"""The shipped arms (`mjcf/<arm>.urdf` → `.xml`, `.acm.json`): each model
against its URDF and its published kinematics, its servos, collision
capsules, allowed-collision matrix and the `chain` backend; and the 7-DoF
arm through what the tasks build on it (every action space, ONNX export,
IK). Module-scoped models and one env keep the file's compiles few."""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from armjax import config, deploy, envs, physics, robots, self_collision, spaces
from armjax.artifacts import Run
from armjax.mjcf import MJCF_DIR, load_model
from armjax.normalize import RunningStats
from armjax.physics.chain import ChainPhysics, supports
from armjax.planning.config import IKConfig
from armjax.planning.ik import solve_ik_target
from armjax.ppo import PPOConfig, make_train
from armjax.urdf import URDFError, convert_urdf

# each shipped arm and the URDF link its end-effector site is the frame of
TIPS = {"aubo_i5": "wrist3_link", "ur5e": "tool0", "panda": "flange"}
ARMS = tuple(TIPS)
SEVEN = "panda"  # the arm that proves nothing assumes six joints


def _compiled(fn, *args):
    """`fn` jitted and compiled for `args` by unoptimized XLA: these programs
    run once, and the compile is what they cost."""
    return jax.jit(fn).lower(*args).compile({"xla_backend_optimization_level": 0})


def _site(model: mujoco.MjModel) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee_site")


@pytest.fixture(scope="module", params=ARMS)
def arm(request) -> tuple[str, mujoco.MjModel]:
    return request.param, load_model(request.param)


# ------------------------------------------------------------ the files


def test_the_three_arms_are_shipped_and_reproduced() -> None:
    assert set(ARMS) <= set(robots.shipped())
    for name in ARMS:  # the committed XML is the converter's output, byte for byte
        assert convert_urdf(MJCF_DIR / f"{name}.urdf") == (MJCF_DIR / f"{name}.xml").read_text(), name
    assert load_model(SEVEN).nu == 7


def test_each_urdf_names_its_source() -> None:
    for name, source in (("ur5e", "Universal Robots"), ("panda", "Franka"), ("aubo_i5", "public kinematic")):
        assert source in (MJCF_DIR / f"{name}.urdf").read_text(), name


# ---------------------------------------------- kinematics, independently


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return (np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
            @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]]))


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def _numbers(el: ET.Element | None, attr: str, default: str) -> list[float]:
    return [float(v) for v in (default if el is None else el.get(attr, default)).split()]


def urdf_fk(urdf: ET.Element, tip: str, q: dict[str, float]) -> np.ndarray:
    """The 4×4 world pose of link `tip`: the URDF's joint transforms composed
    from the root (origin, then the motion about the joint's axis)."""
    by_child = {j.find("child").get("link"): j for j in urdf.findall("joint")}
    path, link = [], tip
    while link in by_child:
        path.append(by_child[link])
        link = by_child[link].find("parent").get("link")
    pose = np.eye(4)
    for j in reversed(path):
        step = np.eye(4)
        step[:3, :3] = _rpy(*_numbers(j.find("origin"), "rpy", "0 0 0"))
        step[:3, 3] = _numbers(j.find("origin"), "xyz", "0 0 0")
        if j.get("type") != "fixed":
            step[:3, :3] = step[:3, :3] @ _rotation(np.array(_numbers(j.find("axis"), "xyz", "1 0 0")), q[j.get("name")])
        pose = pose @ step
    return pose


def test_fk_matches_an_independent_urdf_chain(arm) -> None:
    name, model = arm
    urdf = ET.parse(MJCF_DIR / f"{name}.urdf").getroot()
    data, names = mujoco.MjData(model), [model.joint(i).name for i in range(model.njnt)]
    rng = np.random.default_rng(7)
    for _ in range(32):
        q = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        want = urdf_fk(urdf, TIPS[name], dict(zip(names, q)))
        assert np.linalg.norm(data.site_xpos[_site(model)] - want[:3, 3]) <= 1e-3
        np.testing.assert_allclose(data.site_xmat[_site(model)].reshape(3, 3), want[:3, :3], atol=1e-6)


def _dh(a: float, d: float, alpha: float, theta: float, modified: bool) -> np.ndarray:
    rz, rx = np.eye(4), np.eye(4)
    rz[:3, :3] = _rotation(np.array([0.0, 0, 1]), theta)
    rx[:3, :3] = _rotation(np.array([1.0, 0, 0]), alpha)
    tz, tx = np.eye(4), np.eye(4)
    tz[2, 3], tx[0, 3] = d, a
    return rx @ tx @ rz @ tz if modified else rz @ tz @ tx @ rx


# the published tables the URDFs were written from: (a, d, alpha) per joint
UR5E_DH = [(0, 0.1625, np.pi / 2), (-0.425, 0, 0), (-0.3922, 0, 0), (0, 0.1333, np.pi / 2),
           (0, 0.0997, -np.pi / 2), (0, 0.0996, 0)]  # standard DH, base turned by pi (ur_description)
PANDA_MDH = [(0, 0.333, 0), (0, 0, -np.pi / 2), (0, 0.316, np.pi / 2), (0.0825, 0, np.pi / 2),
             (-0.0825, 0.384, -np.pi / 2), (0, 0, np.pi / 2), (0.088, 0, np.pi / 2), (0, 0.107, 0)]  # + flange


@pytest.mark.parametrize("name", ["ur5e", "panda"])
def test_the_tool_frame_is_the_published_dh_table(name: str) -> None:
    model = load_model(name)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    for _ in range(16):
        q = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        if name == "ur5e":
            pose = _dh(0, 0, 0, np.pi, False)
            for (a, d, alpha), t in zip(UR5E_DH, q):
                pose = pose @ _dh(a, d, alpha, t, False)
        else:
            pose = np.eye(4)
            for (a, d, alpha), t in zip(PANDA_MDH, [*q, 0.0]):
                pose = pose @ _dh(a, d, alpha, t, True)
        np.testing.assert_allclose(data.site_xpos[_site(model)], pose[:3, 3], atol=1e-6)
        np.testing.assert_allclose(data.site_xmat[_site(model)].reshape(3, 3), pose[:3, :3], atol=1e-6)


# ------------------------------------------------------- servos, capsules


def test_gravity_sag_at_home_is_within_5_mm(arm) -> None:
    name, model = arm
    model = physics.prepare_model(model)  # as the tasks simulate it: no contacts, no limit solver
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_kinematics(model, data)
    home = data.site_xpos[_site(model)].copy()
    for _ in range(int(2.0 / model.opt.timestep)):  # 2 s: settled (the servos are critically damped)
        mujoco.mj_step(model, data)
    assert np.abs(data.qvel).max() < 1e-3, name
    assert np.linalg.norm(data.site_xpos[_site(model)] - home) <= 5e-3, name


def _capsules(model: mujoco.MjModel, data: mujoco.MjData) -> dict[int, tuple]:
    """Per moving body: its group-3 capsule as (start, end, radius), world frame."""
    out = {}
    for g in range(model.ngeom):
        if model.geom_group[g] == 3:
            axis = data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g, 1]
            out[int(model.geom_bodyid[g])] = (data.geom_xpos[g] - axis, data.geom_xpos[g] + axis, model.geom_size[g, 0])
    return out


def _outside(points: np.ndarray, capsules: list[tuple]) -> np.ndarray:
    """How far each point lies outside the union of the capsules (m; <= 0 inside)."""
    gaps = []
    for a, b, r in capsules:
        t = np.clip((points - a) @ (b - a) / max(float((b - a) @ (b - a)), 1e-12), 0.0, 1.0)
        gaps.append(np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=-1) - r)
    return np.min(gaps, axis=0)


@pytest.mark.parametrize("name", ["ur5e", "panda"])
def test_the_capsules_cover_the_links(name: str) -> None:
    """One capsule per moving link; every visual cylinder's axis (the link
    bodies the URDF draws) lies within 1 cm of its own link's capsule or its
    neighbours', in random poses: an offset elbow is followed, not cut."""
    model = load_model(name)
    data = mujoco.MjData(model)
    moving = sorted({int(b) for b in model.jnt_bodyid})
    rng = np.random.default_rng(0)
    for _ in range(8):
        data.qpos[:] = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        mujoco.mj_kinematics(model, data)
        caps = _capsules(model, data)
        assert sorted(caps) == moving
        for g in range(model.ngeom):
            body = int(model.geom_bodyid[g])
            if model.geom_group[g] != 1 or body == 0 or model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CYLINDER:
                continue
            near = [caps[b] for b in (body, int(model.body_parentid[body]), *np.flatnonzero(model.body_parentid == body))
                    if b in caps]
            axis = data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g, 1]
            points = data.geom_xpos[g] + np.linspace(-1, 1, 11)[:, None] * axis
            assert _outside(points, near).max() <= 0.01, (name, model.body(body).name)


def test_a_urdf_capsule_is_the_links_capsule(tmp_path) -> None:
    """The UR5e's upper arm gives its capsule: it stays in the arm's plane
    instead of cutting across to the elbow frame; two on a link are refused."""
    g = load_model("ur5e").geom("upper_arm_link_capsule")
    np.testing.assert_allclose(g.pos, [0.2125, 0, 0], atol=1e-9)
    np.testing.assert_allclose(g.size[:2], [0.06, 0.2125])
    text = (MJCF_DIR / "ur5e.urdf").read_text()
    start = text.index("<collision>", text.index('<link name="upper_arm_link">'))
    end = text.index("</collision>", start) + len("</collision>")
    (tmp_path / "twice.urdf").write_text(text[:end] + text[start:end] + text[end:])
    with pytest.raises(URDFError, match="'upper_arm_link' has 2 <capsule> collisions; one capsule per link"):
        convert_urdf(tmp_path / "twice.urdf")


def test_the_stored_acm_is_the_arms(arm) -> None:
    name, model = arm
    acm = self_collision.load_acm(MJCF_DIR / f"{name}.acm.json")
    self_collision.check_acm(acm, load_model(name))  # computed for this geometry
    n = model.nu
    assert len(acm.names) == n and acm.samples >= 100_000
    # parent-child pairs are never checked; some pairs are
    assert all(acm.reasons[acm.all_pairs.index((i, i + 1))] == "adjacent" for i in range(n - 1))
    assert 0 < len(acm.pairs) < len(acm.all_pairs)


# ----------------------------------------------------------------- physics


@pytest.mark.parametrize("name", ["ur5e", "panda"])  # the AUBO's: tests/test_chain.py, at length
def test_chain_simulates_it_as_mujoco_does(name: str) -> None:
    """20 control steps from random states towards random targets, 4 arms:
    the `chain` backend (float32) within 1e-4 rad of mj_step."""
    model = physics.prepare_model(load_model(name))
    assert supports(model) is None, name
    n_sub = physics.substeps(model, 0.02)
    rng = np.random.default_rng(1)
    lo, hi = model.jnt_range.T
    q0, v0, ctrl = rng.uniform(lo, hi, (4, model.nq)), rng.normal(0, 1, (4, model.nv)), rng.uniform(lo, hi, (4, model.nu))
    chain = ChainPhysics(model, n_sub)
    args = [jnp.asarray(x, jnp.float32) for x in (q0, v0, ctrl)]
    def roll(q, v, c):
        return jax.lax.scan(lambda s, _: (jax.vmap(chain.step)(*s, c), s[0]), (q, v), None, length=21)[1][1:]

    got = np.asarray(_compiled(roll, *args)(*args))  # (20 steps, 4 arms, nq)
    data = mujoco.MjData(model)
    for i in range(4):
        data.qpos[:], data.qvel[:], data.ctrl[:] = q0[i], v0[i], ctrl[i]
        for t in range(20):
            for _ in range(n_sub):
                mujoco.mj_step(model, data)
            assert np.abs(got[t, i] - data.qpos).max() < 1e-4, (name, t)


@pytest.mark.mjx
def test_mjx_simulates_the_7dof_arm_as_mujoco_does() -> None:
    model = physics.prepare_model(load_model(SEVEN))
    rng = np.random.default_rng(2)
    lo, hi = model.jnt_range.T
    q0 = rng.uniform(lo + 0.1, hi - 0.1, (2, model.nq))
    # targets a control step away, as the tasks command: saturated servos
    # integrate differently in MJX (see armjax.urdf._force_limits)
    ctrl = q0 + rng.uniform(-0.04, 0.04, q0.shape)
    step = jax.jit(jax.vmap(physics.make("mjx", load_model(SEVEN), 0.02).step))
    q, v = jnp.asarray(q0, jnp.float32), jnp.zeros((2, model.nv), jnp.float32)
    data = mujoco.MjData(model)
    want = []
    for i in range(2):
        data.qpos[:], data.qvel[:], data.ctrl[:] = q0[i], 0.0, ctrl[i]
        for _ in range(10 * physics.substeps(model, 0.02)):
            mujoco.mj_step(model, data)
        want.append(data.qpos.copy())
    for _ in range(10):
        q, v = step(q, v, jnp.asarray(ctrl, jnp.float32))
    np.testing.assert_allclose(np.asarray(q), np.array(want), atol=1e-4)


# ------------------------------------------------- the 7-DoF arm in a task


@pytest.fixture(scope="module")
def seven() -> envs.Env:
    return envs.make("arm_reach", robot=SEVEN, physics="mujoco")


@pytest.fixture(scope="module")
def seven_state(seven):
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    return _compiled(jax.vmap(seven.reset), keys)(keys)


def test_the_task_is_sized_by_the_arm(seven, seven_state) -> None:
    assert seven.action_size == 7 and seven.step_size.shape == (7,)
    assert seven.velocity_limits == (2.175,) * 4 + (2.61,) * 3  # the URDF's, through the model
    assert seven_state.physics.qpos.shape == (2, 7)
    assert seven.observation_layout["qpos"].stop - seven.observation_layout["qpos"].start == 7


def _head_params(space: spaces.ActionSpace, obs: jax.Array, seed: int) -> tuple[tuple, dict]:
    """A space's head inputs (trunk features, and the observation where it
    wants one) and parameters drawn at random for them (no init compiled)."""
    head, feats = space.head(), jnp.zeros((obs.shape[0], 8))
    args = (feats, obs) if getattr(head, "wants_obs", False) else (feats,)
    return args, _random_params(head.init, args, seed)


def test_every_action_space_builds_and_steps_on_the_7dof_arm(seven, seven_state) -> None:
    """Each space's head, sample, log-prob and decode, then one episode step
    of every space's commands at once (one compile for all of them)."""
    built = [spaces.make(n, seven) for n in spaces.SPACES]
    heads = [_head_params(space, seven_state.obs, i) for i, space in enumerate(built)]

    def commands(heads, key, state):
        out = []
        for space, (args, params), k in zip(built, heads, jax.random.split(key, len(built))):
            dist = space.head().apply(params, *args)
            action = space.sample(dist, k)
            assert space.log_prob(dist, action).shape == (2, space.num_heads)
            out.append(space.decode(action, seven, state))
        tiled = jax.tree.map(lambda x: jnp.concatenate([x] * len(built)), state)
        cmd = jnp.concatenate(out)
        return cmd, jax.vmap(seven.step_episode)(tiled, cmd)

    key = jax.random.PRNGKey(1)
    cmd, nxt = _compiled(commands, heads, key, seven_state)(heads, key, seven_state)
    assert cmd.shape == (2 * len(built), 7)
    assert np.all(np.abs(np.asarray(cmd)) <= 1.0)
    assert np.isfinite(np.asarray(nxt.obs)).all() and np.isfinite(np.asarray(nxt.physics.qpos)).all()
    # each of the 7 joints' targets moved by its command (a collision ends an episode, holding them)
    want = jax.vmap(seven.commanded)(jnp.concatenate([seven_state.physics.ctrl] * len(built)), cmd)
    held = np.asarray(nxt.metrics["collision"]) > 0
    np.testing.assert_allclose(np.asarray(nxt.physics.ctrl)[~held], np.asarray(want)[~held], atol=1e-6)


def _random_params(init, args: tuple, seed: int) -> dict:
    """Parameters of `init(key, *args)`'s shapes drawn N(0, 1/fan_in): O(1)
    outputs, without compiling Flax's (orthogonal) initializers."""
    shapes = jax.eval_shape(init, jax.random.PRNGKey(0), *args)
    rng = np.random.default_rng(seed)
    return jax.tree.map(lambda s: jnp.asarray(rng.normal(size=s.shape) / np.sqrt(s.shape[-2] if len(s.shape) >= 2
                                                                                  else 10.0), jnp.float32), shapes)


def test_the_7dof_policy_exports_to_onnx_and_runs(seven, tmp_path) -> None:
    """A hybrid policy (a type, 7 joint increments or a Cartesian step by
    damped least squares on the 7-column Jacobian) in onnxruntime, as JAX."""
    space = spaces.make("h_ppo", seven)
    trainer = make_train(seven, space, PPOConfig(hidden=(32, 16)))
    n = seven.observation_size
    stats = RunningStats(count=jnp.asarray(100.0), mean=jnp.zeros(n), m2=jnp.full(n, 100.0))
    cfg = config.compose(["env=arm_reach", f"robot={SEVEN}", "physics=mujoco"])
    run = Run(cfg, seven, space, trainer, None, _random_params(trainer.network.init, (jnp.zeros((1, n)),), 0), stats, None)
    path = deploy.export_onnx(run, tmp_path / "policy.onnx")
    obs = np.random.default_rng(1).normal(size=(32, n)).astype(np.float32)
    check = deploy.verify(run, path, obs)  # onnxruntime against the JAX policy
    assert check.ok, check.line()
    meta = deploy.numpy_policy.load_policy(path).meta
    assert meta["action_size"] == 7 and len(meta["action_scale"]) == 7 and len(meta["joint_range"]) == 7


def _ee(model: mujoco.MjModel, qs: np.ndarray) -> np.ndarray:
    """The end-effector site's positions (N, 3) at configurations (N, nq), by MuJoCo."""
    data, out = mujoco.MjData(model), []
    for q in qs:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out.append(data.site_xpos[_site(model)].copy())
    return np.array(out)


def test_ik_reaches_targets_on_the_7dof_arm_nearest_the_start(seven) -> None:
    """Targets of random reachable poses, each from a start near a pose that
    reaches it: every target is reached, and of the redundant arm's several
    distinct solutions the first is the one nearest the start, close to it."""
    rng = np.random.default_rng(4)
    lo, hi = np.asarray(seven.joint_low), np.asarray(seven.joint_high)
    q_ref = np.clip(seven.model.key("home").qpos + rng.uniform(-0.6, 0.6, (3, 7)), lo, hi)
    targets = _ee(seven.model, q_ref).astype(np.float32)
    start = np.clip(q_ref + rng.uniform(-0.15, 0.15, q_ref.shape), lo, hi).astype(np.float32)
    cfg = IKConfig(restarts=16, iterations=40, solutions=4)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    solve = jax.vmap(functools.partial(solve_ik_target, seven, cfg), in_axes=(0, None, 0, 0))  # no obstacles
    result = _compiled(solve, targets, None, start, keys)(targets, None, start, keys)
    assert np.asarray(result.reachable).all()
    goal, valid, qs = np.asarray(result.goal), np.asarray(result.valid), np.asarray(result.qpos)
    assert np.linalg.norm(_ee(seven.model, goal) - targets, axis=-1).max() <= cfg.tolerance + 1e-4
    for t in range(3):
        dist = np.linalg.norm(qs[t][valid[t]] - start[t], axis=-1)
        assert len(dist) >= 2 and np.all(np.diff(dist) >= 0) and dist[0] < 0.5, dist


def test_a_multi_turn_arm_draws_its_poses_from_one_turn() -> None:
    """The UR's joints turn +-2 pi: starts and targets of the whole-range
    tasks come from one turn of each, centred on its range (the AUBO's and
    the Panda's ranges are within one turn: theirs are the whole range)."""
    env = envs.make("arm_reach_workspace", robot="ur5e", physics="mujoco")
    assert float(np.max(env.joint_high)) > 6.0
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    state = _compiled(jax.vmap(env.reset), keys)(keys)
    q = np.asarray(state.physics.qpos)
    assert np.abs(q).max() <= np.pi + 1e-6 and np.abs(q).max() > 2.5


def test_ompl_and_toppra_plan_the_7dof_arm_round_an_obstacle() -> None:
    """A held-out obstacle scene whose straight joint-space line is blocked:
    OMPL finds a clear 7-D path and TOPP-RA times it within the arm's limits."""
    from armjax import scenes
    from armjax.planning import Checker, planners, trajectory

    env = envs.make("arm_reach_obstacles", robot=SEVEN, physics="mujoco")
    held = scenes.scene_set(env, 8)
    for i in range(8):
        scene = jax.tree.map(lambda x, i=i: x[i], held)
        checker = Checker(env, scene.info["obstacles"])
        start = np.asarray(scene.physics.ctrl, np.float64)
        goal = np.asarray(scene.info["goal_qpos"], np.float64)
        if not checker.segment(start, goal):
            break
    assert not checker.segment(start, goal), "no scene of 8 needs a detour"
    plan, traj = planners.plan_trajectory(env, scene, timing=trajectory.TimingConfig())
    assert plan.found and plan.path.shape[1] == 7
    assert checker.free(plan.path).all()
    assert np.allclose(traj.q[0], start, atol=1e-9) and np.allclose(traj.q[-1], goal, atol=1e-9)
    velocity = np.asarray(env.velocity_limits) * trajectory.TimingConfig().velocity_scale
    assert (np.abs(traj.qd) <= velocity * (1 + 1e-6)).all()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5e", SEVEN])  # the AUBO's: tests/test_ppo.py
def test_a_short_training_improves_return(name: str) -> None:
    env = envs.make("arm_reach", robot=name, physics="chain", self_collision={"enabled": False, "guard": None})
    cfg = PPOConfig(num_envs=256, rollout_length=16, num_epochs=4, num_minibatches=4, total_env_steps=10**9)
    tr = make_train(env, spaces.make("continuous", env), cfg)
    ts = jax.jit(tr.init)(jax.random.PRNGKey(0))
    step = jax.jit(tr.iterate, static_argnums=1)
    ts, first = step(ts, 8)
    for _ in range(3):
        ts, last = step(ts, 8)
    # against the end of the first chunk: its first iterations see only early-ended episodes
    assert float(last["episode_return"][-1]) > float(first["episode_return"][-1]) + 10
