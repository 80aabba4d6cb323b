"""The `chain` backend against MuJoCo itself: trajectories, mass matrix and
bias forces (nominal and randomized dynamics), the models it refuses, and
gradients through a rollout."""

import contextlib
import copy
import types

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from armjax import physics
from armjax.envs import robust
from armjax.envs.reach.config import ReachConfig
from armjax.mjcf import load_model
from armjax.physics.chain import ChainPhysics, ChainUnsupported, supports
from armjax.scalars import _loop_fence

STEPS = 100  # control steps per trajectory
ARMS = 8
# what robust.Dynamics draws from in the randomized tests
RANDOM = types.SimpleNamespace(mass_scale=(0.6, 1.4), damping_scale=(0.5, 1.5), armature_scale=(0.5, 1.5),
                               gain_scale=(0.6, 1.4))


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return physics.prepare_model(load_model(ReachConfig.scene))


def _precision(dtype):
    """float64 needs x64 switched on, for this test only."""
    return jax.enable_x64(True) if dtype == jnp.float64 else contextlib.nullcontext()


def _with_fields(model: mujoco.MjModel, fields: dict, i: int) -> mujoco.MjModel:
    """A copy of `model` holding arm `i`'s randomized fields: MuJoCo's reference."""
    m = copy.deepcopy(model)
    for k, v in fields.items():
        getattr(m, k)[:] = np.asarray(v[i], np.float64)
    return m


@pytest.fixture(scope="module")
def randomized_fields(model) -> dict:
    """20 arms' randomized model fields, drawn by the environment's own code
    (float32, as it draws them; both sides then use these values)."""
    keys = jax.random.split(jax.random.PRNGKey(1), 20)
    draw = jax.jit(jax.vmap(robust.Dynamics(model, RANDOM).sample))
    return {k: np.asarray(v, np.float64) for k, v in draw(keys).items()}


def _states(model: mujoco.MjModel, rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """Random poses, velocities and servo targets across the joint ranges."""
    lo, hi = model.jnt_range.T
    return rng.uniform(lo, hi, (n, model.nq)), rng.normal(0.0, 1.0, (n, model.nv)), rng.uniform(lo, hi, (n, model.nu))


def _mujoco_trajectory(models: list, q0, v0, ctrl, steps: int, n_substeps: int) -> np.ndarray:
    """(steps, arms, nq) qpos after each control step, by mj_step."""
    out = np.zeros((steps,) + q0.shape)
    for i, m in enumerate(models):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:], d.ctrl[:] = q0[i], v0[i], ctrl[i]
        for t in range(steps):
            for _ in range(n_substeps):
                mujoco.mj_step(m, d)
            out[t, i] = d.qpos
    return out


def _chain_trajectory(ph: ChainPhysics, q0, v0, ctrl, fields: dict, steps: int) -> np.ndarray:
    step = jax.jit(jax.vmap(ph.step))
    q, v = (jnp.asarray(x, ph.dtype) for x in (q0, v0))
    ctrl = jnp.asarray(ctrl, ph.dtype)
    fields = {k: jnp.asarray(x, ph.dtype) for k, x in fields.items()} or None
    out = []
    for _ in range(steps):
        q, v = step(q, v, ctrl, fields)
        out.append(np.asarray(q, np.float64))
    return np.stack(out)


@pytest.mark.parametrize("dtype,tol,randomized", [
    (jnp.float32, 1e-5, False), (jnp.float32, 1e-5, True), (jnp.float64, 1e-9, True),
], ids=["f32-nominal", "f32-randomized", "f64-randomized"])
def test_trajectories_match_mj_step(model, randomized_fields, dtype, tol, randomized):
    """100 control steps from random states towards random targets (forces
    saturate: the clamped-actuator rule of implicitfast is exercised). The
    nominal model's own values are trace-time constants, a code path of its
    own; in float64 it is checked on a smaller model below."""
    n_sub = physics.substeps(model, ReachConfig.ctrl_dt)
    q0, v0, ctrl = _states(model, np.random.default_rng(0), ARMS)
    fields = {k: v[:ARMS] for k, v in randomized_fields.items()} if randomized else {}
    refs = [_with_fields(model, fields, i) for i in range(ARMS)] if fields else [model] * ARMS
    want = _mujoco_trajectory(refs, q0, v0, ctrl, STEPS, n_sub)
    with _precision(dtype):
        got = _chain_trajectory(ChainPhysics(model, n_sub, dtype=dtype), q0, v0, ctrl, fields, STEPS)
    err = np.abs(got - want).max()
    assert err < tol, err


def test_mass_matrix_and_bias_match_mujoco(model, randomized_fields):
    """At random states, half the arms with the nominal dynamics (given as
    fields) and half randomized."""
    fields = {k: v.copy() for k, v in randomized_fields.items()}
    n = len(fields["body_mass"])
    for k, x in fields.items():
        x[: n // 2] = getattr(model, k)
    q, v, _ = _states(model, np.random.default_rng(2), n)
    v *= 3.0
    want_m, want_b = np.zeros((n, model.nv, model.nv)), np.zeros((n, model.nv))
    for i in range(n):
        m = _with_fields(model, fields, i)
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = q[i], v[i]
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, want_m[i])
        want_b[i] = d.qfrc_bias
    with jax.enable_x64(True):
        ph = ChainPhysics(model, 1, dtype=jnp.float64)
        got_m, got_b = (np.asarray(x) for x in jax.jit(jax.vmap(
            lambda q, v, f: (ph.mass_matrix(q, f), ph.bias(q, v, f))))(q, v, fields))
    np.testing.assert_allclose(got_m, want_m, rtol=0, atol=1e-12 * np.abs(want_m).max())
    np.testing.assert_allclose(got_b, want_b, rtol=0, atol=1e-12 * np.abs(want_b).max())
    np.testing.assert_array_equal(got_m, np.swapaxes(got_m, 1, 2))
    assert not np.allclose(fields["body_mass"][-1], model.body_mass)  # the second half is randomized


# a small model using what the arm does not: a slide joint, a hinge with a
# reference angle, a welded side branch, tilted frames and inertias, a
# spring, a motor and a geared velocity servo, gravity off the z axis
_GENERAL = """
<mujoco>
  <option timestep="0.002" integrator="implicitfast" gravity="1 -2 -9"/>
  <worldbody>
    <body pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2">
      <joint name="slide" type="slide" axis="0.3 0.5 0.8" pos="0.1 0 0" damping="2" stiffness="30"
             springref="0.05" armature="0.1"/>
      <inertial pos="0.02 0 0.1" quat="0.8 0.2 0.5 0.1" mass="2" diaginertia="0.03 0.02 0.01"/>
      <body pos="0 0.1 0.2" quat="0.7 0.7 0 0">
        <joint name="hinge" axis="0 0.6 0.8" ref="0.3" damping="0.5" armature="0.02"/>
        <inertial pos="0.1 0.05 0" mass="1" diaginertia="0.01 0.02 0.015"/>
        <body name="welded" pos="0.2 0 0" quat="0.5 0.5 0.5 0.5">
          <inertial pos="0.05 0 0" mass="0.5" diaginertia="0.002 0.003 0.004"/>
        </body>
        <body name="side" pos="0 0.1 0">
          <inertial pos="0 0 0.05" mass="0.3" diaginertia="0.001 0.001 0.001"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="slide" ctrlrange="-5 5" ctrllimited="true"/>
    <velocity joint="hinge" kv="3" gear="2" forcerange="-4 4" forcelimited="true"/>
  </actuator>
</mujoco>
"""


def test_general_chain_matches_mj_step():
    model = physics.prepare_model(mujoco.MjModel.from_xml_string(_GENERAL))
    assert supports(model) is None
    rng = np.random.default_rng(4)
    q0, v0 = rng.normal(0, 0.5, (4, 2)), rng.normal(0, 2.0, (4, 2))
    ctrl = rng.uniform(-8, 8, (4, 2))  # beyond ctrlrange: MuJoCo clamps it
    want = _mujoco_trajectory([model] * 4, q0, v0, ctrl, 50, 5)
    with jax.enable_x64(True):
        got = _chain_trajectory(ChainPhysics(model, 5, dtype=jnp.float64), q0, v0, ctrl, {}, 50)
    assert np.abs(got - want).max() < 1e-10


def test_grad_through_a_rollout_matches_finite_differences():
    """d(final qpos · w)/d(ctrl sequence) over 10 control steps, where no force
    saturates. The small model: the arm's gradient is the same code, but its
    reverse pass takes ~30 s to compile here."""
    model = physics.prepare_model(mujoco.MjModel.from_xml_string(_GENERAL))
    rng = np.random.default_rng(5)
    with jax.enable_x64(True):
        ph = ChainPhysics(model, 5, dtype=jnp.float64)
        q0, v0 = jnp.asarray([0.05, 0.2]), jnp.asarray([0.1, -0.3])
        w = jnp.asarray(rng.normal(size=model.nq))

        def loss(ctrls):
            def one(state, u):
                return ph.step(*state, u), None

            (q, _), _ = jax.lax.scan(one, (q0, v0), ctrls)
            return q @ w

        ctrls = jnp.asarray(rng.uniform(-0.5, 0.5, (10, model.nu)))
        grad = jax.jit(jax.grad(loss))(ctrls)
        f = jax.jit(loss)
        eps = 1e-6
        for _ in range(4):
            d = jnp.asarray(rng.normal(size=ctrls.shape))
            fd = (f(ctrls + eps * d) - f(ctrls - eps * d)) / (2 * eps)
            assert float(jnp.vdot(grad, d)) == pytest.approx(float(fd), rel=1e-6, abs=1e-9)
    assert np.abs(np.asarray(grad)).max() > 1e-3  # the controls do move the arm


@pytest.mark.parametrize("platform, loops, barriers", [("cpu", True, False), ("cuda", False, True)])
def test_the_fence_is_a_loop_on_cpu_and_a_barrier_on_gpu(model, platform, loops, barriers):
    """Lowered for each platform, no device needed: a while loop keeps XLA:CPU
    from recomputing the fenced values; on a GPU the loop would sync with the
    host at every fence, so there it is a barrier."""
    step = jax.jit(jax.vmap(ChainPhysics(model, 2).step))
    q = jnp.zeros((4, model.nq))
    text = step.trace(q, q, jnp.zeros((4, model.nu))).lower(lowering_platforms=(platform,)).as_text()
    assert (text.count("stablehlo.while") > 1) == loops  # one is the substep scan
    assert ("stablehlo.optimization_barrier" in text) == barriers


def test_the_fence_returns_its_values_unchanged_nan_or_not():
    """Its loop runs 0 times, or twice (two swaps) where the first value is
    NaN; groups of odd size and of other shapes or dtypes included, batched
    and not, the count one scalar for the whole batch."""
    def values(x):
        return (x, 2 * x, 3 * x, jnp.stack([x, -x]), (x > 0).astype(jnp.int32))

    for first in (1.5, np.nan):
        x = jnp.asarray([first, -2.0, 0.25])
        want = jax.vmap(values)(x)
        for got in (jax.jit(jax.vmap(_loop_fence))(want), jax.jit(jax.vmap(jax.vmap(_loop_fence)))(
                jax.tree.map(lambda v: v[None], want))):
            for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
                np.testing.assert_array_equal(np.asarray(g).reshape(w.shape), np.asarray(w))
        text = jax.jit(jax.vmap(_loop_fence)).lower(want).as_text()
        assert "stablehlo.select" not in text  # no per-value select: the count is not batched


def test_the_scene_is_supported_once_prepared(model):
    assert supports(model) is None
    ph = physics.make("chain", load_model(ReachConfig.scene), ReachConfig.ctrl_dt)
    assert isinstance(ph, ChainPhysics) and ph.name == "chain" and ph.n_substeps == 5


def _arm(option: str = 'integrator="implicitfast"', joint: str = "", actuator: str = '<position joint="a" kp="10"/>', extra: str = "",
         tail: str = "") -> str:
    """A two-link arm (tests change one thing at a time)."""
    return f"""
<mujoco>
  <option {option}/>
  <worldbody>
    <geom type="plane" size="1 1 0.1"/>
    <body><joint name="a" {joint}/><geom size="0.1"/><site name="s0"/>
      <body pos="0 0 0.3"><joint name="b"/><geom size="0.1"/><site name="s1"/></body>
    </body>
    {extra}
  </worldbody>
  <actuator>{actuator}</actuator>
  {tail}
</mujoco>"""


@pytest.mark.parametrize("xml,prepare,reason", [
    (_arm(), False, "contacts are on"),
    (_arm(joint='range="-1 1" limited="true"'), "constraints", "joint limits"),
    (_arm(tail='<equality><joint joint1="a" joint2="b"/></equality>'), "constraints", "equality"),
    (_arm(option='integrator="Euler"'), True, "integrator mjINT_EULER"),
    (_arm(joint='type="ball"', actuator=""), True, "ball joint"),
    (_arm(joint='pos="0 0 0.1"'), True, "not at its body's origin"),
    (_arm(extra='<body pos="1 0 0"><joint/><geom size="0.1"/></body>'), True, "kinematic tree"),
    (_arm(actuator='<general joint="a" dyntype="filter" dynprm="0.1"/>'), True, "dynamics type"),
    (_arm(actuator='<general joint="a" gaintype="affine" gainprm="1 0 1"/>'), True, "gain type"),
    (_arm(actuator="", tail='<tendon><spatial><site site="s0"/><site site="s1"/></spatial></tendon>'),
     True, "tendon"),
    (_arm(option='integrator="implicitfast" density="1.2"'), True, "fluid"),
])
def test_unsupported_models_are_clear_errors(xml, prepare, reason):
    model = mujoco.MjModel.from_xml_string(xml)
    if prepare:
        model = physics.prepare_model(model, constraints=prepare == "constraints")
    assert reason in (supports(model) or "")
    with pytest.raises(ChainUnsupported, match=f"physics=chain cannot simulate this model: .*{reason}"):
        ChainPhysics(model, 1)
    assert issubclass(ChainUnsupported, ValueError)


def test_float64_without_x64_is_a_clear_error(model):
    ph = ChainPhysics(model, 1, dtype=jnp.float64)
    with pytest.raises(ValueError, match="jax_enable_x64"):
        ph.step(jnp.zeros(6), jnp.zeros(6), jnp.zeros(6))
