"""Physics backends, kinematics and capsule geometry."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from armjax import envs, geometry, kinematics, physics
from armjax.mjcf import load_model


def test_auto_resolves_to_chain_where_it_can():
    cpu = jax.default_backend() == "cpu"
    assert physics.resolve("auto") == "chain"
    model = physics.prepare_model(load_model("scene_reach"), constraints=True)  # joint limits: a constraint
    assert physics.resolve("auto", model) == ("mujoco" if cpu else "mjx")
    assert envs.make("arm_reach").physics.name == "chain"


def test_unknown_backend_is_a_clear_error():
    with pytest.raises(ValueError, match=r"unknown physics backend 'bullet'.*mujoco.*mjx.*auto"):
        physics.resolve("bullet")
    with pytest.raises(ValueError, match="physics"):
        envs.make("arm_reach", physics="bullet")


def test_ctrl_dt_must_be_a_multiple_of_the_timestep():
    with pytest.raises(ValueError, match="ctrl_dt=0.021"):
        envs.make("arm_reach", physics="mujoco", ctrl_dt=0.021)


def test_kinematics_match_mujoco():
    model = load_model("scene_reach")
    chain = kinematics.chain_from_model(model)
    data = mujoco.MjData(model)
    caps = [g for g in range(model.ngeom) if model.geom_group[g] == kinematics.COLLISION_GROUP]
    rng = np.random.default_rng(0)
    fk = jax.jit(chain.ee_and_capsules)
    for _ in range(20):
        q = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        ee, c = fk(jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(ee, data.site("ee_site").xpos, atol=1e-5)
        np.testing.assert_allclose((c.a + c.b) / 2, data.geom_xpos[caps], atol=1e-5)
        axis = data.geom_xmat[caps].reshape(-1, 3, 3)[:, :, 2] * model.geom_size[caps, 1:2]
        np.testing.assert_allclose((c.b - c.a) / 2, axis, atol=1e-5)


def test_jacobian_matches_mujoco():
    model = load_model("scene_reach")
    chain = kinematics.chain_from_model(model)
    data = mujoco.MjData(model)
    q = np.array([0.3, -0.2, 1.2, 0.1, -1.0, 0.4])
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, model.site("ee_site").id)
    np.testing.assert_allclose(chain.ee_jacobian(jnp.asarray(q, jnp.float32)), jacp, atol=1e-5)


def _brute_segment_distance(p1, q1, p2, q2, n=801):
    s = np.linspace(0, 1, n)[:, None]
    a, b = p1 + s * (q1 - p1), p2 + s * (q2 - p2)
    return np.linalg.norm(a[:, None] - b[None], axis=-1).min()


def test_segment_distance_against_brute_force():
    rng = np.random.default_rng(1)
    f = jax.jit(geometry.segment_segment_distance)
    for i in range(100):
        p1, q1, p2, q2 = rng.normal(size=(4, 3))
        if i % 5 == 0:
            q2 = p2  # a sphere
        if i % 7 == 0:
            q1 = p1
        if i % 11 == 0:
            q2 = p2 + (q1 - p1)  # parallel segments
        d = float(f(*(jnp.asarray(x, jnp.float32) for x in (p1, q1, p2, q2))))
        assert d == pytest.approx(_brute_segment_distance(p1, q1, p2, q2), abs=2e-3)
        assert d <= _brute_segment_distance(p1, q1, p2, q2) + 1e-5


def test_nested_vmap_reaches_the_host_as_one_batch():
    env = envs.make("arm_reach", physics="mujoco")
    seeds, n = 2, 3
    keys = jax.random.split(jax.random.PRNGKey(0), seeds * n).reshape(seeds, n, 2)
    states = jax.vmap(jax.vmap(env.reset))(keys)
    # step_episode: the physics without the auto-reset, a smaller program to compile
    step = jax.jit(jax.vmap(jax.vmap(env.step_episode)))
    out = step(states, jnp.full((seeds, n, 6), 0.5))
    assert out.obs.shape == (seeds, n, env.observation_size)
    assert seeds * n in env.physics._batches  # one MuJoCo batch for both axes
    flat = jax.jit(jax.vmap(env.step_episode))(
        jax.tree.map(lambda x: x.reshape((seeds * n,) + x.shape[2:]), states), jnp.full((seeds * n, 6), 0.5)
    )
    # the same numbers up to float rounding: XLA may evaluate sin and cos
    # differently for a (2, 3) batch than for a (6,) one
    np.testing.assert_allclose(out.obs.reshape(seeds * n, -1), flat.obs, rtol=1e-6, atol=1e-7)


def test_host_call_matches_pure_callback(monkeypatch):
    """The host-step primitive and the public `pure_callback` path it
    replaces give the same arms, batched (one axis unbatched) and with
    per-arm model fields."""
    from armjax.physics import mujoco_batch

    env = envs.make("arm_reach", physics="mujoco")
    ph = env.physics
    q = jnp.tile(env.scene.home, (4, 1)) + jnp.linspace(-0.2, 0.2, 4)[:, None]
    v = jnp.zeros((4, 6))
    c = env.scene.home + 0.3
    gains = {"actuator_gainprm": jnp.asarray(np.tile(ph.model.actuator_gainprm, (4, 1, 1)) * 0.9)}

    def run():
        a = jax.jit(jax.vmap(ph.step, in_axes=(0, 0, None)))(q, v, c)
        b = jax.jit(jax.vmap(lambda q, v, f: ph.step(q, v, c, f)))(q, v, gains)
        return a, b

    fast = run()
    monkeypatch.setattr(mujoco_batch, "_host_step_p", None)
    slow = run()
    for x, y in zip(jax.tree.leaves(fast), jax.tree.leaves(slow)):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(fast[0][0], fast[1][0])  # the gains mattered


def test_host_step_does_not_depend_on_earlier_calls():
    """The host call is a pure function of its inputs also while the
    constraint solver runs (joint limits active): the same input gives the
    same output whatever was stepped in between, through the host call or
    on the batch directly (as benchmarks/env_throughput.py's raw row does)."""
    model = load_model("scene_reach")
    ph = physics.make("mujoco", model, 0.02, constraints=True)
    lo, hi = (np.tile(x, (4, 1)).astype(np.float32) for x in ph.model.jnt_range[:6].T)
    fast = np.full((4, 6), 3.0, np.float32)
    into_upper = (hi - 1e-3, fast, hi)  # moving into the upper limits: limit constraints active
    first = ph.step_numpy(*into_upper)
    ph.step_numpy(lo + 1e-3, -fast, lo)
    again = ph.step_numpy(*into_upper)
    b = ph.batch(4)
    b.bind("ctrl")[:] = lo
    b.step(nstep=3)
    after_direct = ph.step_numpy(*into_upper)
    for x, y, z in zip(first, again, after_direct):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z)


def test_state_rows_written_in_one_copy_or_field_by_field_agree():
    ph = physics.make("mujoco", load_model("scene_reach"), 0.02)
    assert ph._rows.contiguous  # MuJoCo's layout: time, qpos, qvel, warm start, ctrl adjoin
    rng = np.random.default_rng(0)
    lo, hi = ph.model.jnt_range[:6].T
    args = (rng.uniform(lo, hi, (5, 6)), rng.normal(size=(5, 6)), rng.uniform(lo, hi, (5, 6)))
    one = ph.step_numpy(*args)
    ph._rows.contiguous = False
    for x, y in zip(one, ph.step_numpy(*args)):
        np.testing.assert_array_equal(x, y)


@pytest.mark.mjx
def test_backends_agree_on_a_trajectory():
    """Same MJCF, same random actions, 50 control steps: MuJoCo C (float64
    inside, float32 at the boundary) and MJX (float32) stay within 1e-4 rad."""
    n, steps = 4, 50
    actions = jax.random.uniform(jax.random.PRNGKey(1), (steps, n, 6), minval=-1, maxval=1)
    result = {}
    for backend in ("mujoco", "mjx"):
        env = envs.make("arm_reach", physics=backend)
        s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n))

        def roll(s, env=env):
            def body(s, a):
                s = jax.vmap(env.step_episode)(s, a)
                return s, (s.physics.qpos, s.reward)

            return jax.lax.scan(body, s, actions)[1]

        result[backend] = jax.jit(roll)(s)
    np.testing.assert_allclose(result["mujoco"][0], result["mjx"][0], atol=1e-4)
    np.testing.assert_allclose(result["mujoco"][1], result["mjx"][1], atol=1e-4)
