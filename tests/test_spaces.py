"""Action spaces: distributions against references, decoders, registry, a PPO smoke run each."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, special, stats

from armjax import envs, spaces
from armjax.envs.base import Env, PhysicsState, State
from armjax.ppo import PPOConfig, make_train
from armjax.spaces import distributions as D
from armjax.spaces.discrete import cartesian_to_joint
from armjax.spaces.hybrid import uses_table

RNG = np.random.default_rng(0)


@pytest.fixture(scope="module")
def arm():
    return envs.make("arm_reach", physics="mujoco")


# ------------------------------------------------------------ categorical
def test_categorical_log_prob_and_entropy_match_numpy():
    logits = RNG.normal(size=(5, 7)).astype(np.float32) * 2
    mask = RNG.random((5, 7)) > 0.4
    mask[:, 0] = True
    action = np.array([0, 1, 2, 3, 6])
    for m in (None, mask):
        allowed = np.ones_like(logits, bool) if m is None else m
        z = np.where(allowed, logits, -np.inf)
        logp = z - special.logsumexp(z, axis=-1, keepdims=True)
        p = np.exp(logp)
        ref_h = -np.where(allowed, p * np.where(allowed, logp, 0), 0).sum(-1)
        got = D.categorical_log_prob(jnp.asarray(logits), jnp.asarray(action), m)
        ok = allowed[np.arange(5), action]
        np.testing.assert_allclose(np.asarray(got)[ok], logp[np.arange(5), action][ok], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(D.categorical_entropy(jnp.asarray(logits), m), ref_h, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(ref_h, stats.entropy(p, axis=-1), rtol=1e-5, atol=1e-6)


def test_categorical_sampling_frequencies_and_mask():
    logits = jnp.array([0.5, -1.0, 1.5, 0.0, 2.0, -0.5])
    mask = jnp.array([True, True, False, True, False, True])
    n = 20_000
    draws = np.asarray(D.categorical_sample(jax.random.PRNGKey(1), jnp.broadcast_to(logits, (n, 6)), mask))
    counts = np.bincount(draws, minlength=6)
    assert counts[~np.asarray(mask)].sum() == 0, "a masked action was sampled"
    p = np.exp(np.asarray(D.categorical_log_probs(logits, mask), np.float64))[np.asarray(mask)]
    _, pvalue = stats.chisquare(counts[np.asarray(mask)], p / p.sum() * n)
    assert pvalue > 1e-3
    assert int(D.categorical_mode(logits, mask)) == 0  # argmax over the valid ones


def test_masked_logits_get_zero_gradient():
    logits = jnp.asarray(RNG.normal(size=(4, 6)), jnp.float32)
    mask = jnp.asarray(RNG.random((4, 6)) > 0.5).at[:, 1].set(True)
    action = jnp.full((4,), 1)

    def objective(lg):
        return D.categorical_log_prob(lg, action, mask).sum() + D.categorical_entropy(lg, mask).sum()

    g = np.asarray(jax.grad(objective)(logits))
    assert np.isfinite(g).all()
    assert np.all(g[~np.asarray(mask)] == 0.0)
    assert np.abs(g[np.asarray(mask)]).sum() > 0


def test_multi_categorical_is_per_head():
    logits = jnp.asarray(RNG.normal(size=(3, 6, 5)), jnp.float32)
    action = jnp.asarray(RNG.integers(0, 5, (3, 6)))
    lp = D.multi_categorical_log_prob(logits, action)
    assert lp.shape == (3, 6)
    ref = special.log_softmax(np.asarray(logits), -1)
    np.testing.assert_allclose(lp, np.take_along_axis(ref, np.asarray(action)[..., None], -1)[..., 0], rtol=1e-5)
    assert D.multi_categorical_entropy(logits).shape == (3, 6)
    assert D.multi_categorical_sample(jax.random.PRNGKey(0), logits).shape == (3, 6)


# --------------------------------------------------------------- Gaussian
def test_gaussian_matches_scipy():
    mean = RNG.normal(size=(4, 6)).astype(np.float32)
    log_std = RNG.normal(size=(4, 6)).astype(np.float32) * 0.5
    x = RNG.normal(size=(4, 6)).astype(np.float32)
    ref = stats.norm.logpdf(x, mean, np.exp(log_std))
    np.testing.assert_allclose(D.gaussian_log_prob(mean, log_std, x), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(D.gaussian_entropy(log_std), stats.norm.entropy(mean, np.exp(log_std)), rtol=1e-5)
    s = np.asarray(D.gaussian_sample(jax.random.PRNGKey(0), jnp.full((50_000,), 0.3), jnp.full((50_000,), -1.0)))
    assert abs(s.mean() - 0.3) < 0.005 and abs(s.std() - np.exp(-1.0)) < 0.005


def test_state_dependent_std_starts_as_the_parameter_and_can_vary_with_the_state():
    from armjax.spaces.continuous import LOG_STD_RANGE, GaussianHead

    head = GaussianHead(3, init_log_std=-0.5, state_std=True)
    features = jnp.asarray(RNG.normal(size=(4, 8)), jnp.float32)
    params = head.init(jax.random.PRNGKey(0), features)
    out = head.apply(params, features)
    np.testing.assert_allclose(out["log_std"], -0.5)  # zero-initialised: as the state-independent head
    kernel = params["params"]["log_std_state"]["kernel"]
    params["params"]["log_std_state"]["kernel"] = jnp.ones_like(kernel) * 10.0
    varied = head.apply(params, features)["log_std"]
    assert float(jnp.std(varied[:, 0])) > 0.1
    assert float(varied.min()) >= LOG_STD_RANGE[0] and float(varied.max()) <= LOG_STD_RANGE[1]


@pytest.mark.parametrize("mean,log_std", [(0.0, 0.0), (0.8, -0.7), (-1.5, 0.4)])
def test_tanh_gaussian_density_and_entropy(mean, log_std):
    sigma = np.exp(log_std)

    def density(a):
        u = np.arctanh(a)
        return stats.norm.pdf(u, mean, sigma) / (1 - a * a)

    a = np.linspace(-0.99, 0.99, 11).astype(np.float32)
    got = D.tanh_gaussian_log_prob(jnp.float32(mean), jnp.float32(log_std), jnp.asarray(a))
    np.testing.assert_allclose(got, np.log(density(a)), rtol=1e-4, atol=1e-4)
    total, _ = integrate.quad(density, -1, 1, limit=200)
    assert abs(total - 1.0) < 1e-4
    # entropy in u-space: H[u] + E[log(1 - tanh²u)], integrated numerically
    ref_h = stats.norm.entropy(mean, sigma) + integrate.quad(
        lambda u: stats.norm.pdf(u, mean, sigma) * 2 * (np.log(2) - u - np.logaddexp(0, -2 * u)), -40, 40, limit=200
    )[0]
    got_h = float(D.tanh_gaussian_entropy(jnp.float32(mean), jnp.float32(log_std)))
    assert abs(got_h - ref_h) < 1e-3
    assert float(D.tanh_gaussian_mode(jnp.float32(mean))) == pytest.approx(np.tanh(mean), abs=1e-6)
    s = D.tanh_gaussian_sample(jax.random.PRNGKey(0), jnp.full((1000,), mean), jnp.full((1000,), 3.0))
    assert np.all(np.abs(np.asarray(s)) < 1.0)
    assert np.all(np.isfinite(np.asarray(D.tanh_gaussian_log_prob(jnp.float32(mean), jnp.float32(3.0), s))))


# ----------------------------------------------------------------- hybrid
def _hybrid_params(batch: int = 4, nu: int = 6):
    return {
        "type_logits": jnp.asarray(RNG.normal(size=(batch, 3)), jnp.float32),
        "mean": jnp.asarray(RNG.normal(size=(batch, 3, nu + 3)), jnp.float32),
        "log_std": jnp.asarray(RNG.normal(size=(batch, 3, nu + 3)) * 0.3, jnp.float32),
    }


def test_hybrid_log_prob_counts_only_used_arguments():
    params = _hybrid_params()
    uses = uses_table(6)
    kind = jnp.array([0, 1, 2, 1])
    args = jnp.asarray(RNG.normal(size=(4, 9)), jnp.float32)
    lp = np.asarray(D.hybrid_log_prob(params["type_logits"], params["mean"], params["log_std"], uses, {"type": kind, "args": args}))
    # perturb every argument the type does not use: nothing changes
    unused = ~np.asarray(uses)[np.asarray(kind)]
    args2 = jnp.where(unused, args + 5.0, args)
    lp2 = D.hybrid_log_prob(params["type_logits"], params["mean"], params["log_std"], uses, {"type": kind, "args": args2})
    np.testing.assert_allclose(lp, lp2, rtol=1e-6)
    # against a direct computation
    for i, k in enumerate(np.asarray(kind)):
        ref_type = special.log_softmax(np.asarray(params["type_logits"][i]))[k]
        used = np.asarray(uses)[k]
        m, s = np.asarray(params["mean"][i, k]), np.exp(np.asarray(params["log_std"][i, k]))
        ref_args = stats.norm.logpdf(np.asarray(args[i]), m, s)[used].sum()
        np.testing.assert_allclose(lp[i], [ref_type, ref_args], rtol=1e-5, atol=1e-5)
    assert lp[2, 1] == 0.0  # hold has no arguments


def test_hybrid_entropy_is_chain_rule():
    params = _hybrid_params()
    uses = np.asarray(uses_table(6))
    h = np.asarray(D.hybrid_entropy(params["type_logits"], params["log_std"], jnp.asarray(uses)))
    p = special.softmax(np.asarray(params["type_logits"]), -1)
    h_args = np.where(uses, stats.norm.entropy(0, np.exp(np.asarray(params["log_std"]))), 0).sum(-1)
    np.testing.assert_allclose(h[:, 0], stats.entropy(p, axis=-1), rtol=1e-5)
    np.testing.assert_allclose(h[:, 1], (p * h_args).sum(-1), rtol=1e-5)


def test_hybrid_sample_is_sequential_and_frequencies_match():
    n = 20_000
    logits = jnp.array([0.3, -0.4, 0.9])
    # distinct per-type means with tiny σ: the arguments reveal which row was used
    mean = jnp.broadcast_to(jnp.arange(3.0)[:, None] * 10.0, (3, 9))
    params = {
        "type_logits": jnp.broadcast_to(logits, (n, 3)),
        "mean": jnp.broadcast_to(mean, (n, 3, 9)),
        "log_std": jnp.full((n, 3, 9), -8.0),
    }
    a = D.hybrid_sample(jax.random.PRNGKey(3), params["type_logits"], params["mean"], params["log_std"])
    kind = np.asarray(a["type"])
    np.testing.assert_allclose(np.asarray(a["args"]), np.repeat(kind[:, None] * 10.0, 9, 1), atol=1e-2)
    counts = np.bincount(kind, minlength=3)
    _, pvalue = stats.chisquare(counts, special.softmax(np.asarray(logits, np.float64)) * n)
    assert pvalue > 1e-3
    mode = D.hybrid_mode(params["type_logits"][:1], params["mean"][:1])
    assert int(mode["type"][0]) == 2 and float(mode["args"][0, 0]) == 20.0


def test_autoregressive_head_conditions_arguments_on_type():
    space = spaces.Hybrid("autoregressive", 6)
    head = space.head()
    x = jnp.asarray(RNG.normal(size=(2, 16)), jnp.float32)
    variables = head.init(jax.random.PRNGKey(0), x)
    # the output layer starts near zero; scale it up so type effects are visible
    variables = jax.tree.map(lambda v: v * 100.0, variables)
    out = head.apply(variables, x)
    assert out["mean"].shape == (2, 3, 9)
    assert float(jnp.abs(out["mean"][:, 0] - out["mean"][:, 1]).max()) > 1e-3
    hp = spaces.Hybrid("h_ppo", 6)
    v2 = hp.head().init(jax.random.PRNGKey(0), x)
    out2 = hp.head().apply(v2, x)
    np.testing.assert_array_equal(out2["mean"][:, 0], out2["mean"][:, 1])


# --------------------------------------------------------------- decoders
def _rest_state(arm):
    state = jax.vmap(arm.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    return state


def test_joint_and_bin_decoders(arm):
    state = _rest_state(arm)
    js = spaces.make("joint_steps", arm, step=0.5)
    cmd = np.asarray(js.decode(jnp.array([4, 12]), arm, state))
    np.testing.assert_array_equal(cmd[0], [0, 0, 0.5, 0, 0, 0])  # action 4: joint 2, +
    np.testing.assert_array_equal(cmd[1], np.zeros(6))  # hold
    assert float(js.decode(jnp.array([5]), arm, state)[0, 2]) == -0.5
    md = spaces.make("multi_discrete", arm)
    np.testing.assert_allclose(md.decode(jnp.array([[0, 1, 2, 3, 4, 2]]), arm, state), [[-1, -0.5, 0, 0.5, 1, 0]])
    fd = spaces.make("flat_discrete", arm)
    all_cmds = np.asarray(fd.decode(jnp.arange(729), arm, state))
    assert len({tuple(c) for c in all_cmds}) == 729 and set(all_cmds.ravel()) == {-1.0, 0.0, 1.0}
    np.testing.assert_array_equal(all_cmds[364], np.zeros(6))  # the middle index holds


def _ee_motion(arm, state, cmd):
    q = state.physics.ctrl
    moved = q + jnp.asarray(cmd) * arm.step_size
    return np.asarray(jax.vmap(arm.chain.ee_pos)(moved) - jax.vmap(arm.chain.ee_pos)(q))


def test_cartesian_steps_move_the_end_effector_along_the_axis(arm):
    state = _rest_state(arm)
    cs = spaces.make("cartesian_steps", arm, step=0.01)
    for action in range(6):
        axis, sign = action // 2, 1.0 if action % 2 == 0 else -1.0
        cmd = cs.decode(jnp.full((2,), action), arm, state)
        assert np.all(np.abs(np.asarray(cmd)) <= 1.0)
        d = _ee_motion(arm, state, cmd)
        assert np.all(sign * d[:, axis] > 0.008), d  # ≈ 1 cm along the axis
        off = np.delete(d, axis, axis=1)
        assert np.all(np.abs(off) < 0.002), d
    np.testing.assert_array_equal(cs.decode(jnp.full((2,), 6), arm, state), 0.0)
    # a step longer than the joints allow is scaled down, direction kept
    big = cartesian_to_joint(arm, state.physics.ctrl, jnp.array([[0.5, 0.0, 0.0]] * 2), 0.05)
    assert np.isclose(np.abs(np.asarray(big)).max(), 1.0)
    assert np.all(_ee_motion(arm, state, big)[:, 0] > 0)


def test_hybrid_decoder_per_type(arm):
    state = _rest_state(arm)
    space = spaces.make("h_ppo", arm, cartesian_step=0.01)
    args = jnp.concatenate([jnp.full((2, 6), 0.3), jnp.tile(jnp.array([[0.0, 0.0, 1.0]]), (2, 1))], -1)
    joint = space.decode({"type": jnp.array([0, 0]), "args": args}, arm, state)
    np.testing.assert_allclose(joint, 0.3)
    cart = space.decode({"type": jnp.array([1, 1]), "args": args}, arm, state)
    assert np.all(_ee_motion(arm, state, cart)[:, 2] > 0.008)
    hold = space.decode({"type": jnp.array([2, 2]), "args": args}, arm, state)
    np.testing.assert_array_equal(hold, 0.0)


def test_modes():
    cont = spaces.Continuous(6, squash="tanh")
    p = {"mean": jnp.full((2, 6), 3.0), "log_std": jnp.zeros((2, 6))}
    np.testing.assert_allclose(cont.mode(p), np.tanh(3.0), rtol=1e-6)
    np.testing.assert_allclose(spaces.Continuous(6).mode(p), 3.0)
    md = spaces.MultiDiscrete("multi_discrete", 6)
    logits = jnp.zeros((1, 6, 5)).at[0, :, 3].set(1.0)
    np.testing.assert_array_equal(md.mode({"logits": logits}), 3)


# --------------------------------------------------------------- registry
def test_registry_names_and_errors(arm):
    expected = {
        "continuous", "continuous_tanh", "joint_steps", "cartesian_steps", "cartesian_continuous", "multi_discrete",
        "flat_discrete", "different_encoders", "separate", "h_ppo", "autoregressive", "separate_heads",
    }
    assert set(spaces.SPACES) == expected
    with pytest.raises(ValueError, match="choose one of .*multi_discrete.*separate_heads"):
        spaces.make("multi_discret", arm)
    with pytest.raises(ValueError, match=r"\['bins'\].*valid: init_log_std"):
        spaces.make("continuous", arm, bins=5)
    with pytest.raises(ValueError, match="valid: step, damping"):
        spaces.make("cartesian_steps", arm, cartesian_step=0.1)
    with pytest.raises(ValueError, match="odd"):
        spaces.make("multi_discrete", arm, bins=4)
    with pytest.raises(ValueError, match="bins=3"):
        spaces.make("flat_discrete", arm, bins=7)
    with pytest.raises(ValueError, match="squash"):
        spaces.Continuous(6, squash="sigmoid")
    with pytest.raises(ValueError, match=r"\(0, 1\]"):
        spaces.make("joint_steps", arm, step=2.0)


# ------------------------------------------------------ PPO smoke runs
class _Chain:
    """A linear 'arm': the end effector is home + A·q, so the Jacobian is A."""

    def __init__(self):
        self.a = jnp.asarray(np.random.default_rng(1).normal(size=(3, 6)) * 0.1, jnp.float32)

    def ee_pos(self, q):
        return jnp.array([0.3, 0.0, 0.3]) + self.a @ q

    def ee_jacobian(self, q):
        return jax.jacfwd(self.ee_pos)(q)


class ToyReach(Env):
    """The arm_reach observation layout over trivial kinematics, to keep compiles short."""

    def __init__(self):
        self.chain = _Chain()
        self.step_size = jnp.full((6,), 0.05)
        self.joint_low, self.joint_high = jnp.full((6,), -3.0), jnp.full((6,), 3.0)

    observation_size = 28
    action_size = 6
    observation_layout = {"qpos": slice(0, 6), "qvel": slice(6, 12), "ee": slice(12, 15), "target": slice(15, 18),
                          "to_target": slice(18, 21), "distance": slice(21, 22), "prev_action": slice(22, 28)}

    def _obs(self, q, target, prev):
        ee = self.chain.ee_pos(q)
        d = target - ee
        return jnp.concatenate([q, jnp.zeros(6), ee, target, d, jnp.linalg.norm(d)[None], prev])

    def reset(self, key, task=None):
        k1, k2 = jax.random.split(key)
        q = jax.random.uniform(k1, (6,), minval=-0.5, maxval=0.5)
        target = self.chain.ee_pos(jax.random.uniform(k2, (6,), minval=-1.0, maxval=1.0))
        info = {"rng": key, "target": target, "prev": jnp.zeros(6), "step": jnp.zeros((), jnp.int32)}
        obs = self._obs(q, target, jnp.zeros(6))
        info["final_obs"] = obs
        z = jnp.zeros(())
        metrics = {k: z for k in ("distance", "success", "collision", "episode_end", "episode_return", "episode_length", "nan_actions", "physics_resets")}
        phys = PhysicsState(qpos=q, qvel=jnp.zeros(6), ctrl=q)
        return State(physics=phys, obs=obs, reward=z, done=z, truncation=z, metrics=metrics, info=info)

    def step_episode(self, state, action):
        action = jnp.clip(action, -1.0, 1.0)
        q = state.physics.ctrl + action * self.step_size
        target = state.info["target"]
        dist = jnp.linalg.norm(target - self.chain.ee_pos(q))
        success = dist < 0.03
        step = state.info["step"] + 1
        trunc = (step >= 20) & ~success
        done = (success | trunc).astype(jnp.float32)
        info = {**state.info, "prev": action, "step": jnp.where(done > 0, 0, step)}
        metrics = {**state.metrics, "distance": dist, "success": success.astype(jnp.float32), "episode_end": done}
        return state.replace(
            physics=PhysicsState(qpos=q, qvel=jnp.zeros(6), ctrl=q),
            obs=self._obs(q, target, action),
            reward=-dist + 10.0 * success,
            done=done,
            truncation=trunc.astype(jnp.float32),
            metrics=metrics,
            info=info,
        )


TINY = PPOConfig(num_envs=32, rollout_length=4, num_epochs=1, num_minibatches=2, hidden=(16,), total_env_steps=32 * 4 * 2, max_reset_fraction=1.0)


def _smoke(env, name, config=TINY):
    space = spaces.make(name, env)
    trainer = make_train(env, space, config)
    key = jax.random.PRNGKey(0)
    # unoptimized XLA halves the compile, which is all these runs cost
    train = jax.jit(trainer.train).lower(key).compile({"xla_backend_optimization_level": 0})
    state, metrics = train(key)
    assert int(state.iteration) == 2
    for k in ("policy_loss", "value_loss", "entropy", "approx_kl"):
        assert np.all(np.isfinite(np.asarray(metrics[k]))), (name, k)
    action = trainer.policy(state.params, state.obs_stats, state.env_state.obs)
    command = space.decode(action, env, state.env_state)
    assert command.shape == (config.num_envs, env.action_size)
    assert np.all(np.abs(np.asarray(command)) <= 1.0)


@pytest.mark.parametrize("name", list(spaces.SPACES))
def test_every_space_trains(name):
    # one multi-head space also exercises the per-head clipped objective
    config = dataclasses.replace(TINY, ratio="per_head") if name == "autoregressive" else TINY
    _smoke(ToyReach(), name, config)


def test_trains_on_arm_reach(arm):
    # one space end to end on the real env: dict actions, DLS under jit, MuJoCo physics
    _smoke(arm, "separate_heads")


def test_cartesian_continuous_moves_the_hand_with_the_joints_that_can_move(arm):
    from armjax.spaces.cartesian import limited_cartesian_to_joint
    from armjax.spaces.discrete import cartesian_to_joint

    dx = jnp.asarray([[0.0, 0.02, -0.01]])
    q = jnp.asarray(arm.scene.home)[None]
    # poses with one joint's target at a limit that the plain solve pushes it past
    stuck = [(j, p) for j in range(arm.action_size)
             for p in (q.at[0, j].set(arm.joint_high[j]), q.at[0, j].set(arm.joint_low[j]))
             if float(cartesian_to_joint(arm, p, dx, 0.05)[0, j]) * float(p[0, j] - q[0, j]) > 0]
    assert stuck
    for j, pose in stuck:
        cmd = limited_cartesian_to_joint(arm, pose, dx, 0.05)[0]
        assert cmd[j] == 0.0 and float(jnp.abs(cmd).max()) > 0.1  # the others make the motion
        moved = np.asarray(arm.chain.ee_jacobian(pose[0])[:, : arm.action_size] @ (cmd * arm.step_size))
        assert moved @ np.asarray(dx[0]) / (np.linalg.norm(moved) * np.linalg.norm(dx)) > 0.9
    # away from the limits it is the plain solve
    np.testing.assert_array_equal(limited_cartesian_to_joint(arm, q, dx, 0.05), cartesian_to_joint(arm, q, dx, 0.05))
