"""PPO core: GAE, losses, normalizer, update step, vmap over seeds, learning."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import envs, spaces
from armjax.normalize import RunningStats
from armjax.ppo import PPOConfig, losses, make_train
from armjax.ppo.config import SHUFFLES
from armjax.ppo.train import DEALS


def _gae_numpy(r, v, done, trunc, v_final, v_last, gamma, lam):
    T = len(r)
    adv = np.zeros_like(r)
    last = np.zeros_like(v_last)
    for t in reversed(range(T)):
        v_next = v[t + 1] if t + 1 < T else v_last
        nd = 1.0 - done[t]
        delta = r[t] + gamma * (nd * v_next + trunc[t] * v_final[t]) - v[t]
        last = delta + gamma * lam * nd * last
        adv[t] = last
    return adv, adv + v


def test_gae_matches_a_numpy_loop_with_terminations_and_truncations():
    rng = np.random.default_rng(0)
    T, N = 12, 5
    r, v, v_final = rng.normal(size=(3, T, N)).astype(np.float32)
    v_last = rng.normal(size=N).astype(np.float32)
    done = np.zeros((T, N), np.float32)
    trunc = np.zeros((T, N), np.float32)
    done[3, 0] = 1  # termination: nothing is bootstrapped
    done[7, 1] = trunc[7, 1] = 1  # truncation: bootstrap from the final obs
    done[11, 2] = 1  # termination at the rollout's end
    done[11, 3] = trunc[11, 3] = 1
    adv, ret = losses.gae(*map(jnp.asarray, (r, v, done, trunc, v_final, v_last)), 0.97, 0.9)
    adv_np, ret_np = _gae_numpy(r, v, done, trunc, v_final, v_last, 0.97, 0.9)
    np.testing.assert_allclose(adv, adv_np, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, ret_np, rtol=1e-5, atol=1e-5)
    # a truncated step's target is r + γ V(final obs); a terminal one's is r
    assert ret[11, 3] == pytest.approx(r[11, 3] + 0.97 * v_final[11, 3], abs=1e-5)
    assert ret[11, 2] == pytest.approx(r[11, 2], abs=1e-5)


@pytest.mark.parametrize("cut", [0, 3, 8, 20])
def test_values_where_evaluates_only_the_masked_rows(cut):
    from armjax.ppo.train import values_where

    obs = jax.random.normal(jax.random.PRNGKey(cut), (20, 5))
    mask = jnp.arange(20) >= 20 - cut  # `cut` rows set: none, a few, as many as max_rows, all
    mask = jax.random.permutation(jax.random.PRNGKey(1), mask)
    rows = []

    def value_fn(x):
        rows.append(x.shape[0])
        return jnp.tanh(x).sum(-1)

    got = jax.jit(lambda o, m: values_where(value_fn, o, m, 8))(obs, mask)
    np.testing.assert_allclose(got, np.where(mask, np.tanh(np.asarray(obs)).sum(-1), 0.0), atol=1e-6)
    assert sorted(rows) == [8, 20]  # traced once per branch: compact and full


def test_loss_terms_match_numpy():
    rng = np.random.default_rng(1)
    B, H = 64, 3
    new_lp, old_lp = rng.normal(scale=0.3, size=(2, B, H))
    adv, new_v, old_v, ret = rng.normal(size=(4, B))
    ent = rng.uniform(size=(B, H))
    args = dict(clip_eps=0.2, value_clip_eps=0.3, normalize_advantages=True)
    out = losses.ppo_loss_terms(*map(jnp.asarray, (new_lp, old_lp, adv, new_v, old_v, ret, ent)), **args)
    a = (adv - adv.mean()) / (adv.std() + 1e-8)
    ratio = np.exp(new_lp.sum(1) - old_lp.sum(1))
    pg = -np.minimum(ratio * a, np.clip(ratio, 0.8, 1.2) * a).mean()
    vc = old_v + np.clip(new_v - old_v, -0.3, 0.3)
    vl = 0.5 * np.maximum((new_v - ret) ** 2, (vc - ret) ** 2).mean()
    assert float(out["policy_loss"]) == pytest.approx(pg, rel=1e-4)
    assert float(out["value_loss"]) == pytest.approx(vl, rel=1e-4)
    assert float(out["entropy"]) == pytest.approx(ent.sum(1).mean(), rel=1e-5)
    log_r = new_lp.sum(1) - old_lp.sum(1)
    assert float(out["approx_kl"]) == pytest.approx(((np.exp(log_r) - 1) - log_r).mean(), rel=1e-4)
    # one clipped objective per head
    per = losses.ppo_loss_terms(*map(jnp.asarray, (new_lp, old_lp, adv, new_v, old_v, ret, ent)), per_head=True, **args)
    r_h = np.exp(new_lp - old_lp)
    pg_h = -np.minimum(r_h * a[:, None], np.clip(r_h, 0.8, 1.2) * a[:, None]).sum(1).mean()
    assert float(per["policy_loss"]) == pytest.approx(pg_h, rel=1e-4)


def test_running_stats_match_numpy_over_concatenated_batches():
    rng = np.random.default_rng(2)
    batches = [rng.normal(loc=3.0, scale=2.0, size=(n, 4)) for n in (7, 100, 1, 33)]
    stats = RunningStats.zeros(4)
    for b in batches:
        stats = stats.update(jnp.asarray(b, jnp.float32))
    all_ = np.concatenate(batches)
    np.testing.assert_allclose(stats.mean, all_.mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats.var, all_.var(0), rtol=1e-4)
    assert float(stats.count) == len(all_)
    z = stats.normalize(jnp.asarray(all_, jnp.float32))
    np.testing.assert_allclose(np.asarray(z).mean(0), 0.0, atol=1e-4)


def test_running_stats_psum_across_devices_equals_one_batch():
    x = np.random.default_rng(3).normal(size=(4, 10, 3)).astype(np.float32)
    f = jax.vmap(lambda b: RunningStats.zeros(3).update(b, axis_name="d"), axis_name="d")
    per_device = f(jnp.asarray(x))
    single = RunningStats.zeros(3).update(jnp.asarray(x.reshape(40, 3)))
    np.testing.assert_allclose(per_device.mean[0], single.mean, rtol=1e-5)
    device0 = jax.tree.map(lambda a: a[0], per_device)
    np.testing.assert_allclose(device0.var, single.var, rtol=1e-5)
    assert float(device0.count) == 40


TINY = dict(num_envs=32, rollout_length=8, num_epochs=2, num_minibatches=2, hidden=(32, 32), total_env_steps=32 * 8 * 2)


def test_one_update_lowers_the_loss_on_a_fixed_batch(reach_env):
    env = reach_env
    space = spaces.make("continuous", env)
    tr = make_train(env, space, PPOConfig(**TINY))
    ts = jax.jit(tr.init)(jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(1), (256, env.observation_size))
    dist, values = tr.network.apply(ts.params, obs)
    actions = space.sample(dist, jax.random.PRNGKey(2))
    old_lp = space.log_prob(dist, actions)
    adv = jax.random.normal(jax.random.PRNGKey(3), (256,))
    ret = values + jax.random.normal(jax.random.PRNGKey(4), (256,))

    def loss(params):
        d, v = tr.network.apply(params, obs)
        t = losses.ppo_loss_terms(space.log_prob(d, actions), old_lp, adv, v, values, ret, space.entropy(d),
                                  clip_eps=0.2, value_clip_eps=None)
        return t["policy_loss"] + 0.5 * t["value_loss"]

    import optax

    opt = optax.adam(1e-3)

    @jax.jit  # one compile, not one per op
    def step(params, state):
        upd, state = opt.update(jax.grad(loss)(params), state)
        return optax.apply_updates(params, upd), state

    params, state, jitted = ts.params, opt.init(ts.params), jax.jit(loss)
    before = float(jitted(params))
    for _ in range(5):
        params, state = step(params, state)
    assert float(jitted(params)) < before


def test_train_vmaps_over_seeds(reach_env):
    env = reach_env
    tr = make_train(env, spaces.make("continuous", env), PPOConfig(**TINY))
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    states, metrics = jax.jit(jax.vmap(tr.train))(keys)
    assert metrics["success_rate"].shape == (3, 2)
    assert states.env_steps.shape == (3,) and float(states.env_steps[0]) == 512
    # different seeds learn differently
    a, b = (jax.tree.leaves(jax.tree.map(lambda x: x[i], states.params)) for i in (0, 1))
    assert not all(np.array_equal(x, y) for x, y in zip(a, b))


def test_config_validation_names_the_bad_value():
    with pytest.raises(ValueError, match="ppo.ratio='both'"):
        PPOConfig(ratio="both")
    with pytest.raises(ValueError, match="not divisible by num_minibatches = 7"):
        PPOConfig(num_envs=32, rollout_length=8, num_minibatches=7)
    with pytest.raises(ValueError, match=r"ppo.shuffle='rows'; choose one of \('steps', 'strata'\)"):
        PPOConfig(shuffle="rows")
    with pytest.raises(ValueError, match="strata deals envs evenly into minibatches: num_envs = 12 is not divisible"):
        PPOConfig(num_envs=12, rollout_length=8, num_minibatches=8, shuffle="strata")


@pytest.mark.parametrize("shuffle", SHUFFLES)
def test_each_epoch_deals_every_step_once(shuffle):
    """Both shuffles deal each (step, env) of the rollout into exactly one
    minibatch; `strata` gives every minibatch E / M envs at each step, and an
    env's steps fall into different minibatches."""
    assert tuple(DEALS) == SHUFFLES
    t, e, m = 16, 64, 8
    step, env = np.meshgrid(np.arange(t), np.arange(e), indexing="ij")
    batch = {"step": jnp.asarray(step), "env": jnp.asarray(env), "obs": jnp.zeros((t, e, 3))}
    dealt = jax.tree.map(np.asarray, DEALS[shuffle](batch, jax.random.PRNGKey(0), m))
    assert dealt["obs"].shape == (m, t * e // m, 3)
    pairs = set(zip(dealt["step"].ravel().tolist(), dealt["env"].ravel().tolist()))
    assert len(pairs) == t * e
    per_step = np.stack([np.bincount(s, minlength=t) for s in dealt["step"]])
    assert (per_step == e // m).all() == (shuffle == "strata")
    # how many of its steps an env has in a minibatch: mixed, never all 16 (a whole segment)
    counts = np.stack([np.bincount(x, minlength=e) for x in dealt["env"]])
    assert counts.max() < t and len(np.unique(counts)) > 2


@pytest.mark.slow
def test_short_training_run_improves_return():
    # self-collision off: early exploration folds the wrist often, which
    # slows the first iterations this short run looks at (tests/test_workspace.py covers it)
    env = envs.make("arm_reach", physics="mujoco", self_collision={"enabled": False, "guard": None})
    cfg = PPOConfig(num_envs=512, rollout_length=16, num_epochs=4, num_minibatches=4, total_env_steps=10**9)
    tr = make_train(env, spaces.make("continuous", env), cfg)
    ts = jax.jit(tr.init)(jax.random.PRNGKey(0))
    step = jax.jit(tr.iterate, static_argnums=1)
    ts, first = step(ts, 8)
    for _ in range(4):
        ts, last = step(ts, 8)
    # the first iterations only see episodes that ended early, so compare
    # against the end of the first chunk
    assert float(last["episode_return"][-1]) > float(first["episode_return"][-1]) + 10
    assert float(last["success_rate"][-1]) > 0.3
