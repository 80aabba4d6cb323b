"""The safety checker: one rule set over every command, in JAX and in NumPy.

A command is the joint position targets (rad) for the next policy step. The
same rules, in this order, see every command; each sees the command the
rules before it let through:

1. `nonfinite`: a NaN or inf target;
2. `joint_limit`: a target outside the joint's range shrunk by `joint_margin`;
3. `jump`: |target - previous target| above `jump_limits` (rad per step);
4. `velocity`: the implied velocity (target - q) / dt above `velocity_limits`;
   `acceleration`: its change against the measured velocity, ((target - q)
   / dt - qvel) / dt, above `acceleration_limits`;
5. `workspace`: the end effector or a link capsule (its end points, with
   its radius) outside the `workspace` box;
6. `clearance`: the arm nearer than `min_clearance` to the table or an
   obstacle; `self_clearance`: two links the allowed-collision matrix checks
   nearer than `min_self_clearance` (the env's analytic capsule distances).
   As the workspace, a rule of 6 fires only where the command also comes
   closer than the previous targets are: moving apart is always let through.

Where a rule fires it acts as configured (`SafetyRules.on_<rule>`):
`clamp` moves each offending joint onto its bound, `scale` shortens the step
from the previous target (rules 2-4: exactly to the first bound it meets;
rules 5-6: to the longest of `fractions` that keeps every rule so far),
`hold` keeps the previous target. Per command the verdict tells which rules
fired (bit i of `fired` for `RULES[i]`) and the first (`first`, -1 if none).

Two implementations, the same verdicts: `check` in JAX (a pure function
over one state and command, vmap-able: held-out scenes, `SafeEnv` in
training) and `SafetyChecker` in NumPy (the robot side: no JAX in the call).
The joint-interval rules are written once over an array module (jnp or np);
forward kinematics and capsule distances have NumPy twins in
`armjax.kinematics` and `armjax.geometry`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from armjax import clearance, geometry, kinematics
from armjax.envs.base import Env, State
from armjax.envs.reach import obstacles as obstacles_lib

Action = Literal["clamp", "scale", "hold"]
RULES = ("nonfinite", "joint_limit", "jump", "velocity", "acceleration", "workspace", "clearance",
         "self_clearance")
JOINT_RULES = RULES[1:5]  # each bounds every joint's target to an interval
SPACE_RULES = RULES[5:]  # each bounds a function of the arm's pose at the target
VALID_ACTIONS: dict[str, tuple[str, ...]] = {
    "nonfinite": ("hold", "clamp"),  # clamp: only the non-finite joints keep their previous target
    **{r: ("clamp", "scale", "hold") for r in JOINT_RULES},
    # a pose has no per-joint bound to clamp to
    **{r: ("scale", "hold") for r in SPACE_RULES},
}
# The simulated servo lags its target: under full-scale bang-bang commands
# the implied velocity (target - q) / dt reached 3.6x the arm's velocity limit
# (p99 2.4x) and its change 144x the limit per second (64 obstacle scenes, 60
# steps). The default limits sit just above that, so that the checker leaves
# every command the action space can give alone and catches the ones beyond.
LAG_STEPS = 4.0
_TOL = 1e-6  # rad: float32 rounding of a command exactly on a bound is not a violation
_UNSET = object()  # no obstacle set parsed yet (None is one: no obstacles)


@dataclasses.dataclass(frozen=True)
class SafetyRules:
    """The rules' settings; `None` limits are read off the env (`resolve`)."""

    joint_margin: float = 0.01  # rad inside each end of a joint's range
    jump_limits: tuple[float, ...] | None = None  # rad per step; None: env.step_size
    velocity_limits: tuple[float, ...] | None = None  # rad/s; None: LAG_STEPS x env.velocity_limits
    acceleration_limits: tuple[float, ...] | None = None  # rad/s^2; None: LAG_STEPS x velocity limits / ctrl_dt
    # (low xyz, high xyz) m, world frame; None: a box around everything the arm reaches
    workspace: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    min_clearance: float = 0.01  # m between the commanded arm and obstacles / table
    min_self_clearance: float = 0.005  # m between checked links (they sit 1.75 cm apart at home)
    # the steps rules 5-6 try when they scale, longest first: 1.0 (the whole step) ... 0.0 (hold)
    fractions: tuple[float, ...] = (1.0, 0.5, 0.25, 0.0)
    on_nonfinite: Action = "hold"
    on_joint_limit: Action = "clamp"
    on_jump: Action = "clamp"
    on_velocity: Action = "clamp"
    on_acceleration: Action = "clamp"
    on_workspace: Action = "scale"
    on_clearance: Action = "scale"
    on_self_clearance: Action = "scale"

    def __post_init__(self):
        for rule in RULES:
            if self.action(rule) not in VALID_ACTIONS[rule]:
                raise ValueError(f"SafetyRules.on_{rule}={self.action(rule)!r}: choose one of "
                                 f"{', '.join(VALID_ACTIONS[rule])}")
        f = self.fractions
        if len(f) < 2 or f[0] != 1.0 or f[-1] != 0.0 or any(a <= b for a, b in zip(f, f[1:])):
            raise ValueError(f"fractions={f}: need 1.0 first, then decreasing, the last must be 0.0 (hold)")
        for name in ("joint_margin", "min_clearance", "min_self_clearance"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 0")
        if self.workspace is not None and not all(lo < hi for lo, hi in zip(*self.workspace)):
            raise ValueError(f"workspace={self.workspace}: need low < high on each axis")

    def action(self, rule: str) -> str:
        return getattr(self, f"on_{rule}")


@struct.dataclass
class Verdict:
    """Which rules fired: bit i of `fired` for `RULES[i]`; `first` the index of
    the first, -1 if none. Arrays from `check`, Python ints from `SafetyChecker`."""

    fired: Any
    first: Any

    def names(self) -> tuple[str, ...]:
        """The fired rules' names (one verdict, on the host)."""
        return tuple(r for i, r in enumerate(RULES) if int(self.fired) >> i & 1)


_CLEAR = Verdict(fired=0, first=-1)  # no rule fired (a verdict is frozen: one serves every such command)


def _verdict(xp: Any, fired: list) -> Verdict:
    bits = sum(xp.asarray(f, xp.int32) << i for i, f in enumerate(fired))
    first = xp.where(bits == 0, -1, xp.argmax(xp.stack([xp.asarray(f) for f in fired])))
    return Verdict(fired=bits, first=first)


# ----------------------------------------------------------- resolved limits
@dataclasses.dataclass(frozen=True, eq=False)
class Limits:
    """The rules with every number read off one env (NumPy constants, float64),
    what both implementations check against."""

    rules: SafetyRules
    low: np.ndarray  # (nu,) joint range, shrunk by the margin
    high: np.ndarray
    jump: np.ndarray  # (nu,) rad per step
    velocity: np.ndarray  # (nu,) rad/s
    acceleration: np.ndarray  # (nu,) rad/s^2
    dt: float  # s per policy step
    box_low: np.ndarray  # (3,) m
    box_high: np.ndarray
    point_radius: np.ndarray  # per point of `NumpyChain.points`: its capsule's radius, 0 for the site
    thresholds: np.ndarray  # (3,) the margins rules 5-6 keep: workspace 0, clearance, self-clearance
    fractions: np.ndarray
    chain: kinematics.Chain
    numpy_chain: kinematics.NumpyChain
    scene: Any  # the env's Scene (the table's clearance) and self-collision
    own: Any  # part (the links'): their clearance functions serve the JAX side
    table_height: float | None  # None: the table is not checked
    table_checked: np.ndarray  # (capsules,) bool
    self_pairs: tuple[tuple[int, int], ...]


def _per_joint(name: str, value: Any, nu: int) -> np.ndarray:
    v = np.asarray(value, np.float64).reshape(-1)
    if v.shape != (nu,) or not (v > 0).all():
        raise ValueError(f"{name}={tuple(value)}: need {nu} values, each > 0")
    return v


def reach_box(chain: kinematics.Chain) -> tuple[np.ndarray, np.ndarray]:
    """A box around every point the arm can reach: centred on its first body,
    half-width the summed offsets of the bodies after it (hinge anchors twice)
    plus the farthest capsule end or site and the largest radius."""
    arm = [b for b in range(1, chain.nbody) if chain.body_in_arm[b]]
    base = np.asarray(chain.body_pos[arm[0]], np.float64)
    links = sum(np.linalg.norm(chain.body_pos[b]) + 2 * np.linalg.norm(chain.joint_pos[b]) for b in arm[1:])
    ends = np.linalg.norm(chain.capsule_center, axis=1) + chain.capsule_half
    reach = links + max(ends.max(initial=0.0), np.linalg.norm(chain.site_pos)) + chain.capsule_radius.max(initial=0.0)
    return base - reach, base + reach


def resolve(env: Env, rules: SafetyRules = SafetyRules()) -> Limits:
    """The rules' numbers for `env` (an arm env: chain, scene, joint limits)."""
    missing = [a for a in ("chain", "scene", "self_collision", "joint_low", "joint_high", "config", "model")
               if not hasattr(env, a)]
    if missing:
        raise ValueError(f"the safety rules need an arm env (armjax.envs.reach); {type(env).__name__} has no "
                         f"{', '.join(missing)}")
    model, config, nu = env.model, env.config, env.action_size
    joints = model.jnt_qposadr[model.actuator_trnid[:, 0]]
    if model.nq != nu or list(joints) != list(range(nu)):
        raise ValueError("the safety rules need one actuator per joint, in joint order")
    low = np.asarray(env.joint_low, np.float64) + rules.joint_margin
    high = np.asarray(env.joint_high, np.float64) - rules.joint_margin
    if not (low < high).all():
        raise ValueError(f"joint_margin={rules.joint_margin}: leaves no range on some joint")
    vel = _per_joint("velocity_limits", rules.velocity_limits or np.multiply(LAG_STEPS, env.velocity_limits), nu)
    acc = rules.acceleration_limits or np.multiply(LAG_STEPS / config.ctrl_dt, env.velocity_limits)
    fk = kinematics.NumpyChain.from_chain(env.chain)
    box = reach_box(env.chain) if rules.workspace is None else tuple(np.asarray(b, np.float64) for b in rules.workspace)
    return Limits(
        rules=rules, low=low, high=high,
        jump=_per_joint("jump_limits", rules.jump_limits or np.asarray(env.step_size, np.float64), nu),
        velocity=vel, acceleration=_per_joint("acceleration_limits", acc, nu), dt=float(config.ctrl_dt),
        box_low=box[0], box_high=box[1],
        point_radius=np.append(np.repeat(fk.radius, 2), 0.0),
        thresholds=np.asarray([0.0, rules.min_clearance, rules.min_self_clearance]),
        fractions=np.asarray(rules.fractions, np.float64), chain=env.chain, numpy_chain=fk, scene=env.scene,
        own=env.self_collision,
        table_height=float(config.table_height) if config.table_collision else None,
        table_checked=np.asarray(env.scene.table_checked, bool), self_pairs=tuple(env.self_collision.pairs),
    )


# --------------------------------------------- rules 1-4 (jnp and np alike)
def _nonfinite_rule(xp: Any, action: str, x: Any, prev: Any) -> tuple[Any, Any]:
    finite = xp.isfinite(x)
    fired = ~finite.all()
    return (xp.where(finite, x, prev) if action == "clamp" else xp.where(fired, prev, x)), fired


def _joint_bounds(xp: Any, lim: Limits, qpos: Any, qvel: Any, prev: Any) -> list[tuple[Any, Any]]:
    """(low, high) of each joint's target under each of `JOINT_RULES`."""
    dt = lim.dt
    coast = qpos + qvel * dt  # where the arm would be next step at its measured velocity
    return [(xp.asarray(lim.low), xp.asarray(lim.high)),
            (prev - lim.jump, prev + lim.jump),
            (qpos - lim.velocity * dt, qpos + lim.velocity * dt),
            (coast - lim.acceleration * dt * dt, coast + lim.acceleration * dt * dt)]


def _joint_rule(xp: Any, action: str, x: Any, prev: Any, low: Any, high: Any) -> tuple[Any, Any]:
    """(the command after one joint-interval rule, whether it fired)."""
    above, below = x > high + _TOL, x < low - _TOL
    out = above | below
    fired = out.any()
    if action == "clamp":
        return xp.where(out, xp.minimum(xp.maximum(x, low), high), x), fired
    if action == "hold":
        return xp.where(fired, prev, x), fired
    # the step's largest part that keeps every offending joint within its
    # bound; one already past it may come back but not go further
    step = x - prev
    part = (xp.where(above, high, low) - prev) / xp.where(step == 0, 1.0, step)
    s = xp.where(out, xp.minimum(xp.maximum(part, 0.0), 1.0), 1.0).min()
    return xp.where(s == 1.0, x, prev + s * step), fired


def _joint_rules(xp: Any, lim: Limits, qpos: Any, qvel: Any, prev: Any, x: Any, start: int = 0) -> tuple[Any, list]:
    """Rules 2-4 from `JOINT_RULES[start]` on: (the command, fired per rule)."""
    fired = []
    for rule, (low, high) in list(zip(JOINT_RULES, _joint_bounds(xp, lim, qpos, qvel, prev)))[start:]:
        x, f = _joint_rule(xp, lim.rules.action(rule), x, prev, low, high)
        fired.append(f)
    return x, fired


# ------------------------------------------------------------- rules 5-6
def _candidates(xp: Any, fractions: Any, prev: Any, x: Any) -> Any:
    """(fractions, nu): the step's parts; the first is `x` and the last `prev`, exactly."""
    parts = prev + fractions[:, None] * (x - prev)
    whole = (fractions == 1.0)[:, None]
    return xp.where(whole, x, xp.where((fractions == 0.0)[:, None], prev, parts))


def _select(xp: Any, ok: Any, holds: tuple[bool, ...]) -> tuple[Any, list]:
    """The candidate rules 5-6 let through, in order, and which fired.

    `ok` (candidates, rules): candidate i keeps rule r (the last candidate,
    the previous target, keeps all). A rule fires where the candidate chosen
    so far breaks it; it then holds, or takes the longest shorter candidate
    that keeps it and every rule before it."""
    k = ok.shape[0]
    later = xp.arange(k)
    cur, fired, so_far = xp.asarray(0), [], None
    for r, hold in enumerate(holds):
        so_far = ok[:, r] if so_far is None else so_far & ok[:, r]
        f = ~ok[cur, r]
        nxt = k - 1 if hold else xp.argmax(so_far & (later > cur))
        cur = xp.where(f, nxt, cur)
        fired.append(f)
    return cur, fired


def _keeps(xp: Any, m: Any, thresholds: Any) -> Any:
    """(candidates, rules): which candidate keeps which rule, by its margins `m`
    against the last candidate's (the previous target's). The last keeps all,
    also where a margin is NaN (an obstacle given as NaN): then nothing moves."""
    last = (xp.arange(m.shape[0]) == m.shape[0] - 1)[:, None]
    return geometry.keeps_clear(m, m[-1], thresholds) | last


def parse_obstacles(obstacles: dict | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One obstacle dict (the env's info["obstacles"] layout) as segments:
    (starts (slots, 3), directions (slots, 3), radii (slots,)), a radius -inf
    where a slot is empty (its clearance then +inf)."""
    if obstacles is None:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    c, h = np.asarray(obstacles["center"], np.float64), np.asarray(obstacles["half_axis"], np.float64)
    r, active = np.asarray(obstacles["radius"], np.float64), np.asarray(obstacles["active"], bool)
    if c.ndim != 2 or c.shape[1] != 3 or h.shape != c.shape or r.shape != c.shape[:1] or active.shape != r.shape:
        raise ValueError("obstacles: need center and half_axis (slots, 3), radius and active (slots,); got "
                         f"{c.shape}, {h.shape}, {r.shape}, {active.shape}")
    # an empty slot's numbers may be anything (NaN too): it is measured as a point at the origin
    on = active[:, None]
    start, direction = np.where(on, c - h, 0.0), np.where(on, 2.0 * h, 0.0)
    if not math.isfinite(start.sum() + direction.sum() + r[active].sum()):
        raise ValueError("obstacles: an active slot is not finite")
    return start, direction, np.where(active, r, -np.inf)


def _holds(lim: Limits) -> tuple[bool, ...]:
    return tuple(lim.rules.action(r) == "hold" for r in SPACE_RULES)


def _margins_jax(lim: Limits, q: jax.Array, obstacles: dict | None) -> jax.Array:
    """(3,): workspace, world (table, obstacles) and self margins at `q`, m; the env's
    clearance functions on one pass of forward kinematics."""
    ee, caps = lim.chain.ee_and_capsules(q)
    pts = jnp.concatenate([caps.a, caps.b, ee[None]])  # the order of `NumpyChain.points_world`
    inside = jnp.minimum(pts - lim.box_low, lim.box_high - pts).min(-1) - lim.point_radius
    world = jnp.asarray(jnp.inf, jnp.float32)
    if lim.table_height is not None:
        world = jnp.minimum(world, lim.scene.table_clearance(caps))
    if obstacles is not None:
        world = jnp.minimum(world, jnp.min(obstacles_lib.slot_clearance(caps, obstacles)))
    return jnp.stack([inside.min(), world, lim.own.clearance(caps)])


def check(lim: Limits, qpos: jax.Array, qvel: jax.Array, prev_target: jax.Array, target: jax.Array,
          obstacles: dict | None = None) -> tuple[jax.Array, Verdict]:
    """The rules on one command, in JAX: (safe target, verdict); vmap for a batch.

    `obstacles`: the env's obstacle slots (`state.info["obstacles"]`) or None."""
    x, f0 = _nonfinite_rule(jnp, lim.rules.on_nonfinite, target, prev_target)
    x, fired = _joint_rules(jnp, lim, qpos, qvel, prev_target, x)
    cands = _candidates(jnp, jnp.asarray(lim.fractions, jnp.float32), prev_target, x)
    m = jax.vmap(lambda q: _margins_jax(lim, q, obstacles))(cands)
    cur, space = _select(jnp, _keeps(jnp, m, jnp.asarray(lim.thresholds, jnp.float32)), _holds(lim))
    return cands[cur], _verdict(jnp, [f0] + fired + space)


# ------------------------------------------------------ the compiled loop
def jax_checker(env: Env, rules: SafetyRules = SafetyRules()) -> Callable[..., tuple[jax.Array, Verdict]]:
    """`check` bound to `env`'s limits: `(qpos, qvel, prev_target, target, obstacles=None)`."""
    lim = resolve(env, rules)
    return lambda qpos, qvel, prev_target, target, obstacles=None: check(lim, qpos, qvel, prev_target, target,
                                                                         obstacles)


def safety_filter(env: Env, rules: SafetyRules = SafetyRules()) -> Callable[[State, jax.Array], tuple]:
    """`(state, action) -> (safe action, verdict)` for one env (vmap for a batch):
    the action's targets (`env.commanded`) through the rules, back in action units."""
    lim = resolve(env, rules)

    def filtered(state: State, action: jax.Array) -> tuple[jax.Array, Verdict]:
        p = state.physics
        target = env.commanded(p.ctrl, action)
        safe, verdict = check(lim, p.qpos, p.qvel, p.ctrl, target, state.info.get("obstacles"))
        return (safe - p.ctrl) / env.step_size, verdict

    return filtered


def filtered_actor(env: Env, act: Callable, rules: SafetyRules = SafetyRules()) -> Callable:
    """`act(states, key)` (`armjax.evaluate.make_actor`) with every command through the rules."""
    filtered = jax.vmap(safety_filter(env, rules))

    def safe(states: State, key: jax.Array) -> jax.Array:
        return filtered(states, act(states, key))[0]

    return safe


class SafeEnv(Env):
    """`env` whose every step passes the action through the rules first; the
    metrics `safety/<rule>` say which fired. Everything else is `env`'s."""

    def __init__(self, env: Env, rules: SafetyRules = SafetyRules()):
        self.env, self.rules = env, rules
        self._filter = safety_filter(env, rules)
        self.episode_length, self.observation_layout = env.episode_length, env.observation_layout
        self.step_size, self.obstacle_slots = env.step_size, env.obstacle_slots

    def __getattr__(self, name: str) -> Any:
        # only what the wrapper lacks: the arm's chain, model, config, clearances
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    def reset(self, key: jax.Array, task: dict[str, jax.Array] | None = None) -> State:
        state = self.env.reset(key, task)
        zero = jnp.zeros(())
        return state.replace(metrics={**state.metrics, **{f"safety/{r}": zero for r in RULES}})

    def step_episode(self, state: State, action: jax.Array) -> State:
        safe, verdict = self._filter(state, action)
        nxt = self.env.step_episode(state, safe)
        flags = {f"safety/{r}": (verdict.fired >> i & 1).astype(jnp.float32) for i, r in enumerate(RULES)}
        return nxt.replace(metrics={**nxt.metrics, **flags})


# --------------------------------------------------------- the robot side
class SafetyChecker:
    """The rules on the robot side, without JAX: built once from the env, then
    `check(qpos, qvel, prev_target, target, obstacles) -> (safe target, verdict)`
    per command.

    The verdicts are `check`'s (the tests compare them). The geometry runs in
    the compiled kernels of `armjax.clearance`; the rest is a few NumPy calls,
    cut where the outcome is already known: rules 1-4 are tested at once and
    applied one by one only from the first that fires; rules 5-6 measure the
    whole step first, and the ladder of shorter steps only when it breaks one
    of them.
    """

    def __init__(self, env: Env, rules: SafetyRules = SafetyRules()):
        self.limits = lim = resolve(env, rules)
        self.nu = nu = env.action_size
        self._holds = _holds(lim)
        self._hold_mask = np.asarray(self._holds, bool)
        # rules 2-4 as |target - centre| <= half, the centres (joint-range
        # middle, prev, q, q + qvel dt) laid out as `_centres` builds them
        self._mid = (lim.low + lim.high) / 2
        self._half = np.concatenate([(lim.high - lim.low) / 2, lim.jump, lim.velocity * lim.dt,
                                     lim.acceleration * lim.dt ** 2]).reshape(4, nu) + _TOL
        n = len(lim.numpy_chain.radius)
        # workspace: each point's box shrunk by its radius; table: the checked capsules' ends
        self._box_low = lim.box_low + lim.point_radius[:, None]
        self._box_high = lim.box_high - lim.point_radius[:, None]
        # table: the checked capsules' ends (none when the table is not checked)
        ends = np.flatnonzero(np.tile(lim.table_checked, 2) & (lim.table_height is not None))
        self._table_points = ends
        self._table_offset = np.tile(lim.numpy_chain.radius, 2)[ends] + (lim.table_height or 0.0)
        self._n = n
        self._layouts: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._last_obstacles: tuple = (_UNSET, None, None)  # (dict, parsed, pairs)
        self._chain = lim.numpy_chain.kernel_args
        self._whole = np.empty((1, 3))  # the whole step's margins, written by `clearance.command_clear`
        # the compiled kernels compile at their first call: here, not inside the control loop
        self.margins(((lim.low + lim.high) / 2)[None], self._obstacles(None))
        self._clear(self._mid, np.zeros(nu), self._mid, self._mid, None)
        self._space_rules(self._mid, self._mid, None, np.full((1, 3), -1.0))

    def _pairs(self, obstacles: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, ...]:
        """The segment pairs to measure for these obstacles (each capsule with
        each slot, then the checked link pairs; `clearance.segment_gaps`'
        numbering) and each pair's summed radius, once per slot count."""
        slots, n = len(obstacles[2]), self._n
        if slots not in self._layouts:
            pairs = [(c, n + s) for c in range(n) for s in range(slots)] + list(self.limits.self_pairs)
            i, j = (np.asarray(pairs, np.intp).reshape(-1, 2).T if pairs else (np.zeros(0, np.intp),) * 2)
            self._layouts[slots] = (np.ascontiguousarray(i), np.ascontiguousarray(j))
        i, j = self._layouts[slots]
        radius = np.concatenate([self.limits.numpy_chain.radius, obstacles[2]])
        return i, j, radius[i] + radius[j]

    def _obstacles(self, obstacles: dict | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(starts (slots, 3), directions (slots, 3), radii (slots,)); a radius is
        -inf where a slot is empty (its clearance then inf). Kept for the last
        obstacle set: a scene's obstacles stay put."""
        if self._last_obstacles[0] is obstacles:
            return self._last_obstacles[1]
        parsed = parse_obstacles(obstacles)
        self._last_obstacles = (obstacles, parsed, self._pairs(parsed))
        return parsed

    def margins(self, q: np.ndarray, obstacles: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
        """(k, 3): workspace, world and self margins (m) of configurations `q` (k, nq)."""
        start, direction, _ = obstacles
        pts = self.limits.numpy_chain.points_world(q)
        i, j, radius = self._last_obstacles[2] if self._last_obstacles[1] is obstacles else self._pairs(obstacles)
        gap = clearance.segment_gaps(pts, self._n, start, direction, i, j, radius)
        return clearance.arm_margins(pts, self._box_low, self._box_high, self._table_points, self._table_offset,
                                     gap, self._n * len(start))

    def _space_rules(self, prev: np.ndarray, x: np.ndarray, obstacles: dict | None,
                     whole: np.ndarray | None = None) -> tuple[np.ndarray, list]:
        """Rules 5-6: (the command, fired per rule); `whole`: the margins of `x`, where measured."""
        lim, obs = self.limits, self._obstacles(obstacles)
        if whole is None:
            whole = self.margins(x[None], obs)
        if (whole[0] >= lim.thresholds).all():
            return x, [False] * len(SPACE_RULES)
        # the ladder of shorter steps in one compiled call (`clearance.space_ladder`)
        i, j, radius = self._last_obstacles[2]  # `_obstacles` just parsed or kept them
        safe, fired = clearance.space_ladder(prev, x, lim.fractions, self._hold_mask, lim.thresholds, self._chain,
                                             self._box_low, self._box_high, self._table_points, self._table_offset,
                                             obs[0], obs[1], i, j, radius, self._n * len(obs[0]), whole)
        return safe, fired.tolist()

    def check(self, qpos: np.ndarray, qvel: np.ndarray, prev_target: np.ndarray, target: np.ndarray,
              obstacles: dict | None = None) -> tuple[np.ndarray, Verdict]:
        """(safe target (nu,), verdict) for one command; NumPy only.

        qpos, qvel and prev_target must be finite: a bad reading is a fault
        for the controller to handle, not a command to filter."""
        qpos, qvel, prev, x = (np.asarray(qpos, np.float64), np.asarray(qvel, np.float64),
                               np.asarray(prev_target, np.float64), np.asarray(target, np.float64))
        if not qpos.shape == qvel.shape == prev.shape == x.shape == (self.nu,):
            raise ValueError(f"check: qpos, qvel, prev_target, target need shape ({self.nu},); got {qpos.shape}, "
                             f"{qvel.shape}, {prev.shape}, {x.shape}")
        # the common case, a command no rule touches, in one compiled call; the
        # rest from where that call found the first rule to act on
        code = self._clear(qpos, qvel, prev, x, obstacles)
        if code == 0:
            return x, _CLEAR
        if code == 1:
            x, space = self._space_rules(prev, x, obstacles, self._whole)
            bits = sum(1 << (5 + i) for i, f in enumerate(space) if f)
            return x, Verdict(fired=bits, first=5 + space.index(True) if bits else -1)
        return self._rules(qpos, qvel, prev, x, obstacles)

    def _clear(self, qpos: np.ndarray, qvel: np.ndarray, prev: np.ndarray, x: np.ndarray,
               obstacles: dict | None) -> int:
        """`clearance.command_clear` on one command: 0 no rule fires, 1 only rules 5-6 may, 2 any may."""
        start, direction, _ = self._obstacles(obstacles)
        i, j, radius = self._last_obstacles[2]
        return clearance.command_clear(qpos, qvel, prev, x, self._mid, self._half, self.limits.dt,
                                       self.limits.thresholds, self._chain, self._box_low, self._box_high,
                                       self._table_points, self._table_offset, start, direction, i, j, radius,
                                       self._n * len(start), self._whole)

    def _rules(self, qpos: np.ndarray, qvel: np.ndarray, prev: np.ndarray, x: np.ndarray,
               obstacles: dict | None) -> tuple[np.ndarray, Verdict]:
        """Every rule in turn, each acting where it fires."""
        centres = np.concatenate([self._mid, prev, qpos, qpos + qvel * self.limits.dt])
        fired = [False] * len(RULES)
        if not math.isfinite(centres.sum() + x.sum()):
            if not np.isfinite(centres).all():
                raise ValueError("check: qpos, qvel and prev_target must be finite")
            x, f = _nonfinite_rule(np, self.limits.rules.on_nonfinite, x, prev)
            fired[0] = bool(f)
        broken = (np.abs(x - centres.reshape(4, self.nu)) > self._half).any(axis=1)
        if broken.any():
            start = int(np.argmax(broken))
            x, joint = _joint_rules(np, self.limits, qpos, qvel, prev, x, start)
            fired[1 + start:5] = [bool(f) for f in joint]
        x, fired[5:] = self._space_rules(prev, x, obstacles)
        bits = sum(1 << i for i, f in enumerate(fired) if f)
        return x, Verdict(fired=bits, first=fired.index(True) if bits else -1)
