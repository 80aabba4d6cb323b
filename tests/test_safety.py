"""The safety checker (`armjax.safety`): its rules, their actions, and the
JAX and NumPy implementations giving the same verdicts and targets.

Every JAX check runs through one compiled batch of `N` commands per rule set
(cases are padded to it), so the file compiles each set once."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from armjax import safety

N = 128
BOX = ((-0.8, -0.8, -0.2), (0.8, 0.8, 1.0))  # a workspace the arm can leave
SETS = {
    "default": safety.SafetyRules(workspace=BOX),
    "hold": safety.SafetyRules(workspace=BOX, **{f"on_{r}": "hold" for r in safety.RULES}),
    "scale": safety.SafetyRules(workspace=BOX, on_nonfinite="clamp",
                                **{f"on_{r}": "scale" for r in safety.JOINT_RULES}),
}
KEYS = ("center", "half_axis", "radius", "active")


@pytest.fixture(scope="module")
def checkers(obstacle_env):
    return {k: safety.SafetyChecker(obstacle_env, r) for k, r in SETS.items()}


@pytest.fixture(scope="module")
def batched():
    return {}


def as32(x):
    """The inputs both sides see: float32 values (the JAX side's precision)."""
    return np.asarray(x, np.float32).astype(np.float64)


def run_both(checkers, batched, name, cases):
    """`cases` (qpos, qvel, prev, target, obstacles) through both sides:
    (numpy targets, numpy bits, numpy first, jax targets, jax bits, jax first)."""
    chk = checkers[name]
    if name not in batched:
        batched[name] = jax.jit(jax.vmap(functools.partial(safety.check, chk.limits)))
    n = len(cases)
    pad = cases + [cases[0]] * (N - n)
    arrays = [jnp.asarray(np.stack([c[i] for c in pad]), jnp.float32) for i in range(4)]
    obs = {k: jnp.asarray(np.stack([c[4][k] for c in pad])) for k in KEYS}
    obs = {k: v if k == "active" else v.astype(jnp.float32) for k, v in obs.items()}
    tj, vj = batched[name](*arrays, obs)
    out = [chk.check(*c) for c in cases]
    return (np.stack([o[0] for o in out]), np.array([o[1].fired for o in out]), np.array([o[1].first for o in out]),
            np.asarray(tj)[:n], np.asarray(vj.fired)[:n], np.asarray(vj.first)[:n])


def far_obstacles(slots=3):
    return {"center": np.tile([0.0, 0.0, -10.0], (slots, 1)), "half_axis": np.zeros((slots, 3)),
            "radius": np.full(slots, 0.05), "active": np.zeros(slots, bool)}


def case(q, prev=None, target=None, qvel=None, obstacles=None):
    q = as32(q)
    prev = q if prev is None else as32(prev)
    return (q, as32(np.zeros_like(q) if qvel is None else qvel), prev, as32(prev if target is None else target),
            obstacles or far_obstacles())


def random_cases(env, chk, rng, n):
    """Nominal and adversarial commands, cycling: nominal, non-finite, beyond the
    limits, huge jumps, a lagging or fast arm, into an obstacle, and full-range
    poses (into the table, the links into each other, out of the box)."""
    step, lo, hi = np.asarray(env.step_size), np.asarray(env.joint_low), np.asarray(env.joint_high)
    out = []
    for i in range(n):
        kind = i % 7
        q = rng.uniform(lo, hi) if kind == 6 else rng.uniform(-1.2, 1.2, 6) + np.asarray(env.scene.home)
        q = np.clip(q, lo, hi)
        prev = np.clip(q + rng.normal(0, 0.02, 6), lo, hi)
        qvel = rng.normal(0, 1.0, 6)
        target = prev + rng.uniform(-1, 1, 6) * step
        if kind == 1:
            target[rng.integers(6)] = rng.choice([np.nan, np.inf, -np.inf])
        elif kind == 2:
            j = rng.integers(6)
            target[j] = rng.choice([-1, 1]) * (hi[j] + rng.uniform(0, 0.5))
        elif kind == 3:
            target = prev + rng.uniform(-10, 10, 6) * step
        elif kind == 4:
            prev = q + rng.choice([-1, 1], 6) * rng.uniform(2, 6, 6) * step
            qvel = rng.normal(0, 8, 6)
            target = prev + rng.uniform(-1, 1, 6) * step
        ee = chk.limits.numpy_chain.ee_and_capsules(as32(np.clip(np.where(np.isfinite(target), target, prev),
                                                                  lo, hi)))[0]
        obs = {"center": ee + rng.normal(0, 0.15, (3, 3)), "half_axis": rng.normal(0, 0.05, (3, 3)),
               "radius": rng.uniform(0.03, 0.06, 3), "active": rng.uniform(size=3) < 0.7}
        if kind == 5:
            obs["center"][0], obs["active"][0] = ee, True
        # an empty slot may hold anything
        obs["center"][~obs["active"]] = np.nan
        out.append(case(q, prev, target, qvel, {k: obs[k] if k == "active" else as32(obs[k]) for k in KEYS}))
    return out


# ------------------------------------------------------------------ config
def test_rules_refuse_a_ladder_that_cannot_hold():
    with pytest.raises(ValueError, match="the last must be 0.0"):
        safety.SafetyRules(fractions=(1.0, 0.5))


def test_rules_refuse_an_action_a_rule_cannot_take():
    with pytest.raises(ValueError, match=r"on_workspace='clamp': choose one of scale, hold"):
        safety.SafetyRules(on_workspace="clamp")
    with pytest.raises(ValueError, match=r"on_jump='freeze': choose one of clamp, scale, hold"):
        safety.SafetyRules(on_jump="freeze")


def test_limits_come_from_the_env(obstacle_env):
    env, lim = obstacle_env, safety.resolve(obstacle_env)
    assert np.allclose(lim.low, np.asarray(env.joint_low) + 0.01) and np.allclose(lim.jump, env.step_size)
    assert np.allclose(lim.velocity, safety.LAG_STEPS * np.asarray(env.velocity_limits))
    assert lim.dt == env.config.ctrl_dt and lim.self_pairs == env.self_collision.pairs
    with pytest.raises(ValueError, match="velocity_limits=.*need 6 values"):
        safety.resolve(env, safety.SafetyRules(velocity_limits=(1.0, 2.0)))


def test_numpy_twins_match_the_env(obstacle_env, checkers):
    """The NumPy margins are the env's own clearances (collision_margin, self_clearance)."""
    env, chk = obstacle_env, checkers["default"]
    rng = np.random.default_rng(1)
    q = as32(rng.uniform(np.asarray(env.joint_low), np.asarray(env.joint_high), (N, 6)))
    obs = random_cases(env, chk, rng, 1)[0][4]
    ours = chk.margins(q, chk._obstacles(obs))
    jobs = {k: jnp.asarray(v) for k, v in obs.items()}
    world = jax.jit(jax.vmap(lambda x: env.collision_margin(x, jobs)))(jnp.asarray(q, jnp.float32))
    own = jax.jit(jax.vmap(env.self_clearance))(jnp.asarray(q, jnp.float32))
    assert np.allclose(ours[:, 1], world, atol=2e-6) and np.allclose(ours[:, 2], own, atol=2e-6)


# ------------------------------------------------- JAX and NumPy agree
@pytest.mark.parametrize("name", list(SETS))
def test_both_sides_agree_on_random_and_adversarial_commands(obstacle_env, checkers, batched, name):
    cases = random_cases(obstacle_env, checkers[name], np.random.default_rng(0), N)
    tn, bn, fn, tj, bj, fj = run_both(checkers, batched, name, cases)
    assert np.array_equal(bn, bj) and np.array_equal(fn, fj)
    assert np.allclose(tn, tj, atol=5e-6, rtol=0)
    # the batch exercises every rule
    assert all(((bn >> i) & 1).any() for i in range(len(safety.RULES))), [((bn >> i) & 1).sum() for i in range(8)]
    assert np.isfinite(tn).all()


# ------------------------------------------------------- each rule fires
def injected(env, chk):
    """rule -> one command that breaks it, and no rule before it."""
    step, hi = np.asarray(env.step_size), np.asarray(env.joint_high)
    home = np.asarray(env.scene.home, np.float64)
    e0 = np.eye(6)[0]
    vl = np.asarray(env.velocity_limits)
    at_limit = home.copy()
    at_limit[0] = hi[0] - 0.02
    out = {
        "nonfinite": case(home, target=home + np.where(np.arange(6) == 2, np.nan, 0.0)),
        "joint_limit": case(at_limit, target=at_limit + 0.015 * e0),
        "jump": case(home, target=home + 2 * step * e0),
        "velocity": case(home, prev=home + 3.5 * step * e0, target=home + 4.4 * step * e0, qvel=0.5 * vl * e0),
        "acceleration": case(home, target=home + 0.9 * step * e0, qvel=-6 * vl * e0),
    }
    rng = np.random.default_rng(2)
    poses = as32(rng.uniform(np.asarray(env.joint_low), np.asarray(env.joint_high), (4000, 6)))
    moved = as32(poses + 0.9 * step * np.sign(rng.normal(size=(4000, 6))))
    none = chk._obstacles(None)
    now, new = chk.margins(poses, none), chk.margins(moved, none)
    thr = chk.limits.thresholds
    fine = (now >= thr + 1e-3).all(1)
    for rule, r in (("workspace", 0), ("clearance", 1), ("self_clearance", 2)):
        k = np.flatnonzero(fine & (new[:, r] < thr[r] - 1e-3) & (new[:, :r] >= thr[:r] + 1e-3).all(1))[0]
        out[rule if rule != "clearance" else "table"] = case(poses[k], target=moved[k], obstacles=far_obstacles())
    # an obstacle on the path of the end effector: clear at the previous target, hit by the command
    target = home + 0.9 * step * (np.eye(6)[1] + np.eye(6)[2])
    ee0, ee1 = (chk.limits.numpy_chain.ee_and_capsules(as32(x))[0] for x in (home, target))
    obs = far_obstacles()
    obs["center"][0], obs["radius"][0], obs["active"][0] = ee1 + 0.6 * (ee1 - ee0), 0.01, True
    out["clearance"] = case(home, target=target, obstacles=obs)
    return out


def test_each_rule_fires_first_on_its_injected_command(obstacle_env, checkers, batched):
    cases = injected(obstacle_env, checkers["default"])
    tn, bn, fn, tj, bj, fj = run_both(checkers, batched, "default", list(cases.values()))
    expected = [safety.RULES.index("clearance" if k == "table" else k) for k in cases]
    assert list(fn) == expected and list(fj) == expected
    assert np.array_equal(bn, bj) and np.allclose(tn, tj, atol=5e-6, rtol=0)
    env = obstacle_env
    # the table and self cases are what they say: the env's own clearances
    table, own = cases["table"][3], cases["self_clearance"][3]
    none = {k: jnp.asarray(v) for k, v in far_obstacles().items()}
    assert float(env.collision_margin(jnp.asarray(table, jnp.float32), none)) < 0.01
    assert float(env.self_clearance(jnp.asarray(own, jnp.float32))) < 0.005


# ------------------------------------------------------------ the actions
def test_each_action_does_what_it_says(obstacle_env, checkers, batched):
    env, cases = obstacle_env, injected(obstacle_env, checkers["default"])
    names = list(cases)
    prev = {k: c[2] for k, c in cases.items()}
    target = {k: c[3] for k, c in cases.items()}
    step, hi = np.asarray(env.step_size), np.asarray(env.joint_high)
    out = {s: dict(zip(names, run_both(checkers, batched, s, list(cases.values()))[0])) for s in SETS}
    d, c, h = out["default"], out["scale"], out["hold"]
    # clamp: the offending joint onto its bound, the others as commanded
    assert np.isclose(d["joint_limit"][0], hi[0] - 0.01) and np.allclose(d["joint_limit"][1:], target["joint_limit"][1:])
    assert np.isclose(d["jump"][0], prev["jump"][0] + step[0])
    # scale: the whole step shortened to the first bound it meets
    s = (d["jump"][0] - prev["jump"][0]) / (target["jump"][0] - prev["jump"][0])
    assert np.allclose(c["jump"], prev["jump"] + s * (target["jump"] - prev["jump"]), atol=1e-6)
    # rules 5-6 scale: the longest shorter step of the ladder that keeps clear
    f = (d["clearance"] - prev["clearance"]) / np.where(target["clearance"] == prev["clearance"], 1,
                                                       target["clearance"] - prev["clearance"])
    assert f[1] in (0.5, 0.25, 0.0) or np.isclose(f[1], 0.5) or np.isclose(f[1], 0.25)
    # hold: the previous target, whatever the rule
    for k in names:
        assert np.allclose(h[k], prev[k]), k
    # non-finite: hold keeps everything, clamp only the bad joint
    assert np.allclose(d["nonfinite"], prev["nonfinite"])
    assert np.isfinite(c["nonfinite"]).all() and c["nonfinite"][2] == prev["nonfinite"][2]


# ------------------------------------- the compiled loop: filter and SafeEnv
def test_safe_env_never_commands_into_the_margin(obstacle_env):
    """Random full-scale commands for 40 steps in 64 obstacle scenes: through
    `SafeEnv`, the commanded arm's margin to obstacles and table never falls
    below min(min_clearance, its previous value), and the flags say which
    rule fired; without it, the margin does fall."""
    env, rules = obstacle_env, safety.SafetyRules(min_clearance=0.02)
    safe = safety.SafeEnv(env, rules)
    margin = jax.vmap(lambda s: env.collision_margin(s.physics.ctrl, s.info["obstacles"]))
    states = safe.reset_batch(jax.random.split(jax.random.PRNGKey(3), 64))

    @functools.partial(jax.jit, static_argnums=2)
    def run(states, key, filtered):
        step = jax.vmap((safe if filtered else env).step_episode)

        def body(s, k):
            a = jax.random.choice(k, jnp.asarray([-1.0, 1.0]), (64, env.action_size))
            nxt = step(s, a)
            return nxt.replace(metrics=s.metrics), (margin(s), margin(nxt), nxt.metrics.get("safety/clearance"))
        return jax.lax.scan(body, states, jax.random.split(key, 40))[1]

    key = jax.random.PRNGKey(4)
    before, after, fired = run(states, key, True)
    assert bool(jnp.all(after >= jnp.minimum(rules.min_clearance, before) - 1e-6))
    assert float(fired.sum()) > 0
    before, after, _ = run(states, key, False)
    assert bool(jnp.any(after < jnp.minimum(rules.min_clearance, before) - 1e-6))


def test_safety_filter_holds_on_nonfinite_and_passes_clear_commands(obstacle_env):
    env = obstacle_env
    check = jax.jit(jax.vmap(safety.safety_filter(env, safety.SafetyRules(min_clearance=0.0))))
    states = env.reset_batch(jax.random.split(jax.random.PRNGKey(0), 2))
    # no obstacles anywhere near in the second scene (all slots off): a small command passes whole
    obs = states.info["obstacles"]
    off = obs["active"].at[1].set(False)
    states = states.replace(info={**states.info, "obstacles": {**obs, "active": off}})
    actions = jnp.stack([jnp.full(env.action_size, jnp.nan), jnp.full(env.action_size, 0.3)])
    a, verdict = check(states, actions)
    first = safety.Verdict(fired=int(verdict.fired[0]), first=int(verdict.first[0]))
    assert first.names() == ("nonfinite",) and first.first == 0
    assert np.array_equal(np.asarray(a[0]), np.zeros(env.action_size))
    assert int(verdict.fired[1]) == 0 and np.allclose(np.asarray(a[1]), 0.3, atol=1e-5)
