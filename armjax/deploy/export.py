"""A trained policy off the trainer: one op list, written as ONNX and as NumPy.

    python -m armjax deploy export runs/foo                 # policy.onnx and policy.npz, each verified
    python -m armjax deploy export runs/foo --format numpy -o arm.npz

Every action space exports. The exported policy is the deterministic policy
of a run: raw observation (N, obs_size) -> action (N, nu) in env units
[-1, 1], the joint-target increment `env.commanded(ctrl, action)` takes,
with the observation normalizer, the actor and the space's decode inside:

* `continuous`/`continuous_tanh`: the mean (tanh-squashed), clipped;
* `joint_steps`/`flat_discrete`: the arg-max action's row of its command table;
* `multi_discrete`/`different_encoders`/`separate`: each joint's arg-max bin
  value (the per-joint MLPs as block-diagonal matrices, one product each);
* `cartesian_steps`: the arg-max displacement turned into joint commands by
  damped least squares on the end-effector Jacobian, which the program
  computes from the observation's joint angles (forward kinematics of the
  env's chain, constants read off the MjModel);
* `h_ppo`/`autoregressive`/`separate_heads`: the arg-max type, then its
  arguments (clipped joint increments, or a Cartesian step by DLS, or hold).

`policy_program(run)` builds the op list (`armjax.deploy.numpy_policy.Program`);
`export_onnx` lowers it to an ONNX graph, `export_numpy` saves it as an
`.npz` that `NumpyPolicy` runs with NumPy alone. Both files carry the same
metadata: the observation layout feature by feature (what a driver must
feed), the action's units and the joint limits. `verify` checks a file
against JAX; `exported_success` plays the held-out scenes with it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from armjax import normalize, scenes
from armjax.artifacts import Run
from armjax.deploy import numpy_policy
from armjax.deploy.numpy_policy import INPUT, OUTPUT, NumpyPolicy, Op, OnnxPolicy, Program, load_policy
from armjax.envs.base import PhysicsState, State
from armjax.spaces import cartesian as spaces_cartesian

CONTINUOUS_SPACES = ("continuous", "continuous_tanh")
# one categorical whose action indexes a fixed table of joint commands
TABLE_SPACES = ("joint_steps", "flat_discrete")
# K bins per joint, one arg-max each
BIN_SPACES = ("multi_discrete", "different_encoders", "separate")
HYBRID_SPACES = ("h_ppo", "autoregressive", "separate_heads")
# end-effector displacements turned into joint commands at the arm's pose
CARTESIAN_SPACES = ("cartesian_steps", "cartesian_continuous")
EXPORTABLE_SPACES = CONTINUOUS_SPACES + TABLE_SPACES + CARTESIAN_SPACES + BIN_SPACES + HYBRID_SPACES
# the command is a row of a constant table: it is equal to JAX's or wrong
EXACT_SPACES = TABLE_SPACES + BIN_SPACES
# decoded at the arm's pose: damped least squares on the Jacobian
POSE_SPACES = CARTESIAN_SPACES + HYBRID_SPACES
ONNX_ACTIVATIONS = ("tanh", "relu", "elu", "silu")
OPSET = 17
# the file format version written: the one opset 17 came with (onnx 1.12),
# which every onnxruntime since 1.12 reads, not the newest the installed
# onnx package knows (a robot computer's runtime is often older)
IR_VERSION = 8
TOLERANCE = 1e-5  # max |exported - JAX| for spaces whose command is computed
# ... but at a joint limit `cartesian_continuous` solves without the joints
# there, where J Jᵀ is conditioned by the damping alone: float32 rounding
# grows to 7.5e-5 on observations past the joint ranges (3.7e-7 within them)
TOLERANCES = {"cartesian_continuous": 1e-4}


# ------------------------------------------------------------ the op list
class _Builder:
    """Appends ops; an array argument becomes a named constant."""

    def __init__(self):
        self.ops: list[Op] = []
        self.consts: dict[str, np.ndarray] = {}

    def const(self, value: Any) -> str:
        value = np.asarray(value)
        dtype = np.int64 if np.issubdtype(value.dtype, np.integer) else np.float32
        name = f"c{len(self.consts)}"
        self.consts[name] = np.ascontiguousarray(value, dtype)
        return name

    def __call__(self, kind: str, *inputs: Any, **attrs: Any) -> str:
        names = tuple(x if isinstance(x, str) else self.const(x) for x in inputs)
        out = f"v{len(self.ops)}_{kind}"
        self.ops.append(Op(kind, names, out, attrs))
        return out

    def program(self, action: str, meta: dict) -> Program:
        if not self.ops or self.ops[-1].output != action:
            raise AssertionError("the action must be the last op's value")
        ops = self.ops[:-1] + [self.ops[-1]._replace(output=OUTPUT)]
        return Program(tuple(ops), dict(self.consts), meta)


def _check_exportable(run: Run) -> None:
    if run.space.name not in EXPORTABLE_SPACES:
        raise ValueError(f"action_space={run.space.name!r} cannot be exported; "
                         f"exportable: {', '.join(EXPORTABLE_SPACES)}")
    act = run.trainer.config.activation
    if act not in ONNX_ACTIVATIONS:
        raise ValueError(f"ppo.activation={act!r} cannot be exported; exportable: {', '.join(ONNX_ACTIVATIONS)}")


def policy_program(run: Run) -> Program:
    """The deterministic policy of a loaded run (`armjax.artifacts.load_run`) as an op list."""
    _check_exportable(run)
    b = _Builder()
    p = jax.device_get(run.params)["params"]
    net_in = _normalized(b, run)
    # `separate`'s per-joint policies read the observation, not the trunk
    features = None if run.space.name == "separate" else _trunk(b, run, p["actor"], net_in)
    action = _HEADS[_family(run.space.name)](b, run, p["policy_head"], features, net_in)
    return b.program(action, policy_meta(run))


def _family(name: str) -> str:
    for family in (CONTINUOUS_SPACES, TABLE_SPACES, BIN_SPACES, HYBRID_SPACES, CARTESIAN_SPACES):
        if name in family:
            return name if family is CARTESIAN_SPACES else family[0]
    raise ValueError(f"action_space={name!r}; exportable: {', '.join(EXPORTABLE_SPACES)}")


def _normalized(b: _Builder, run: Run) -> str:
    """The network's input: `RunningStats.normalize` with the run's statistics."""
    if not run.trainer.config.normalize_observations:
        return INPUT
    x, stats = INPUT, run.obs_stats
    # before any data the normalizer passes observations through; the clip applies either way
    if float(stats.count) > 0:
        x = b("div", b("sub", x, np.asarray(stats.mean)), np.asarray(stats.std))
    return b("clip", x, lo=-normalize.CLIP, hi=normalize.CLIP)


def _dense(p: dict) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(p["kernel"], np.float32), np.asarray(p["bias"], np.float32)


def _trunk(b: _Builder, run: Run, trunk: dict, x: str) -> str:
    for i in range(len(trunk)):
        x = _activation(b, run.trainer.config.activation, b("gemm", x, *_dense(trunk[f"Dense_{i}"])))
    return x


def _activation(b: _Builder, act: str, z: str) -> str:
    if act == "silu":
        return b("mul", z, b("sigmoid", z))
    return b(act, z)


# ------------------------------------------------------------------ heads
def _continuous_head(b: _Builder, run: Run, p: dict, features: str, obs: str) -> str:
    mean = b("gemm", features, *_dense(p["Dense_0"]))
    if run.space.name == "continuous_tanh":
        mean = b("tanh", mean)
    return b("clip", mean, lo=-1.0, hi=1.0)


def _table_head(b: _Builder, run: Run, p: dict, features: str, obs: str) -> str:
    space = run.space
    table = np.asarray(space.decode(jnp.arange(space.num_actions), run.env, None))  # (actions, nu)
    index = b("argmax", b("gemm", features, *_dense(p["Dense_0"])), axis=-1)
    return b("gather", table, index, axis=0)


def _cartesian_head(b: _Builder, run: Run, p: dict, features: str, obs: str) -> str:
    index = b("argmax", b("gemm", features, *_dense(p["Dense_0"])), axis=-1)
    dx = b("gather", np.asarray(run.space.table), index, axis=0)  # (N, 3) metres
    return _dls(b, run.env, _joint_angles(b, run.env), dx, run.space.damping)


def _cartesian_continuous_head(b: _Builder, run: Run, p: dict, features: str, obs: str) -> str:
    """`spaces.cartesian.limited_cartesian_to_joint` of the clipped mean displacement."""
    space, env = run.space, run.env
    dx = b("mul", b("clip", b("gemm", features, *_dense(p["Dense_0"])), lo=-1.0, hi=1.0), np.float32(space.step))
    q = _joint_angles(b, env)
    cmd = _dls(b, env, q, dx, space.damping)
    eps = np.float32(spaces_cartesian.AT_LIMIT)
    high = b("mul", b("step", b("sub", q, np.asarray(env.joint_high, np.float32) - eps)),
             b("sub", np.float32(1.0), b("step", b("sub", np.float32(0.0), cmd))))  # at the top, pushed up
    low = b("mul", b("step", b("sub", np.asarray(env.joint_low, np.float32) + eps, q)),
            b("sub", np.float32(1.0), b("step", cmd)))  # at the bottom, pushed down
    return _dls(b, env, q, dx, space.damping, free=b("sub", np.float32(1.0), b("max", high, low)))


def _bins(b: _Builder, run: Run, logits: str) -> str:
    """Logits (N, nu·K), joint-major -> each joint's arg-max bin value (N, nu)."""
    space = run.space
    index = b("argmax", b("reshape", logits, shape=[space.action_size, space.bins]), axis=-1)
    return b("gather", np.asarray(space.values), index, axis=0)


def _bin_head(b: _Builder, run: Run, p: dict, features: str, obs: str) -> str:
    if run.space.name == "multi_discrete":
        return _bins(b, run, b("gemm", features, *_dense(p["Dense_0"])))
    heads = _stacked_layers(p["StackedMLP_0"])
    if run.space.name == "different_encoders":
        return _bins(b, run, _stacked(b, features, heads))
    # separate: joint j's MLP reads the task features and joint j's own, picked
    # from the normalized observation by its first layer's rows
    module = run.space.head()
    size = run.env.observation_size
    for j, layers in enumerate(heads):
        rows = list(module.task) + [s + j for s in module.joint_start]
        kernel, bias = layers[0]
        wide = np.zeros((size, kernel.shape[1]), np.float32)
        wide[rows] = kernel
        layers[0] = (wide, bias)
    return _bins(b, run, _stacked(b, obs, heads))


def _stacked_layers(p: dict) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """A StackedMLP's parameters as per head, per layer (kernel (in, out), bias (out,))."""
    layers = [_dense(p[f"StackedDense_{i}"]) for i in range(len(p))]
    return [[(k[h], bb[h]) for k, bb in layers] for h in range(layers[0][0].shape[0])]


def _stacked(b: _Builder, x: str, heads: list, cols: list[slice] | None = None) -> str:
    """Independent MLPs (tanh between layers) over one input, their outputs side
    by side: the first layers as one wide product, the others block-diagonal.
    `cols`: the output columns kept of each head."""
    if cols is not None:
        heads = [layers[:-1] + [(layers[-1][0][:, c], layers[-1][1][c])] for layers, c in zip(heads, cols)]
    x = b("gemm", x, np.concatenate([h[0][0] for h in heads], axis=1), np.concatenate([h[0][1] for h in heads]))
    for i in range(1, len(heads[0])):
        kernels = [h[i][0] for h in heads]
        x = b("gemm", b("tanh", x), _block_diag(kernels), np.concatenate([h[i][1] for h in heads]))
    return x


def _block_diag(blocks: list[np.ndarray]) -> np.ndarray:
    out = np.zeros((sum(k.shape[0] for k in blocks), sum(k.shape[1] for k in blocks)), np.float32)
    r = c = 0
    for k in blocks:
        out[r:r + k.shape[0], c:c + k.shape[1]] = k
        r, c = r + k.shape[0], c + k.shape[1]
    return out


def _hybrid_head(b: _Builder, run: Run, p: dict, features: str, obs: str) -> str:
    """Type by arg-max; joint_move: its clipped joint arguments; cartesian_move:
    DLS of its clipped Cartesian arguments × step; hold: zeros (Hybrid.decode)."""
    space, nu = run.space, run.space.action_size
    kind = b("argmax", b("gemm", features, *_dense(p["type"])), axis=-1)
    # (N, nu + 3): joint_move's joint arguments, then cartesian_move's Cartesian ones
    args = b("clip", _hybrid_args(b, run, p, features), lo=-1.0, hi=1.0)
    joint = b("slice", args, axis=1, start=0, stop=nu)
    dx = b("mul", b("slice", args, axis=1, start=nu, stop=nu + 3), np.float32(space.cartesian_step))
    cart = _dls(b, run.env, _joint_angles(b, run.env), dx, space.damping)
    return b("select", kind, joint, b("select", kind, cart, np.zeros((1, nu)), value=1), value=0)


def _hybrid_args(b: _Builder, run: Run, p: dict, features: str) -> str:
    nu = run.space.action_size
    cols = [slice(0, nu), slice(nu, nu + 3)]  # the slice each of joint_move, cartesian_move reads
    if run.space.name == "h_ppo":  # one argument head for every type
        return b("gemm", features, *_dense(p["args"]))
    if run.space.name == "separate_heads":
        return _stacked(b, features, _stacked_layers(p["args"])[:2], cols)
    # autoregressive: one MLP over [features, one-hot(type)]; per type the
    # one-hot row of its first kernel is a bias
    names = [f"args_hidden{i}" for i in range(len(run.space.hidden))] + ["args"]
    shared = [_dense(p[n]) for n in names]
    kernel, bias = shared[0]
    f = kernel.shape[0] - 3
    heads = [[(kernel[:f], bias + kernel[f + t])] + shared[1:] for t in (0, 1)]
    return _stacked(b, features, heads, cols)


_HEADS: dict[str, Callable[..., str]] = {
    "continuous": _continuous_head, "joint_steps": _table_head, "cartesian_steps": _cartesian_head,
    "cartesian_continuous": _cartesian_continuous_head,
    "multi_discrete": _bin_head, "h_ppo": _hybrid_head,
}


# -------------------------------------------------- kinematics and DLS
def _joint_angles(b: _Builder, env: Any) -> str:
    """The newest frame's joint angles (N, nu), un-normalised as the env
    normalises them: q = qpos_feature · half_range + mid, as one product."""
    mid = np.asarray((env.joint_high + env.joint_low) / 2, np.float32)
    half = np.asarray((env.joint_high - env.joint_low) / 2, np.float32)
    start, nu = env.observation_layout["qpos"].start, env.action_size
    pick = np.zeros((env.observation_size, nu), np.float32)
    pick[start + np.arange(nu), np.arange(nu)] = half
    return b("gemm", INPUT, pick, mid)


def _hom(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, pos
    return t


def _skew(u: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])


def _chain_path(env: Any) -> list[int]:
    """The bodies from the world to the end-effector site's, checked to hold joints 0..nu-1 in order."""
    chain, nu = env.chain, env.action_size
    path, body = [], chain.site_body
    while body > 0:
        path.append(body)
        body = chain.body_parent[body]
    path.reverse()
    joints = [chain.body_qadr[b] for b in path if chain.body_qadr[b] >= 0]
    if joints != list(range(nu)) or env.model.nq != nu:
        raise ValueError(f"the Cartesian decode exports for a serial arm whose site path holds joints 0..{nu - 1} "
                         f"in order and nq == nu; this model has joints {joints} on the path, nq={env.model.nq}")
    return path


def _chain_constants(env: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Forward kinematics as constants: (M (2J, 16J), bias (16J,), points (J, 4, 2), site (4, 1)).

    Joint j's transform from the previous joint's frame is linear in its
    (cos, sin): L_j · (I + sin·P + (1 − cos)·Q), L_j the fixed body
    transforms since that joint, P and Q from the axis u and anchor p
    (Rodrigues about an axis through p, as kinematics.Chain composes it), so
    all J transforms are one product [cos q, sin q] @ M + bias. points[j]
    holds [u; 0] and [p; 1]: the joint's world axis and anchor, from its frame.
    """
    chain = env.chain
    fixed, local, points = np.eye(4), [], []
    for body in _chain_path(env):
        fixed = fixed @ _hom(chain.body_rot[body], chain.body_pos[body])
        if chain.body_qadr[body] < 0:
            continue
        u, anchor = chain.joint_axis[body], chain.joint_pos[body]
        k = _skew(u)
        p_, q_ = np.zeros((4, 4)), np.zeros((4, 4))
        p_[:3, :3], p_[:3, 3] = k, -k @ anchor
        q_[:3, :3], q_[:3, 3] = k @ k, -k @ k @ anchor
        local.append((fixed @ (np.eye(4) + q_), fixed @ p_, -fixed @ q_))
        points.append(np.stack([np.append(u, 0.0), np.append(anchor, 1.0)], axis=1))
        fixed = np.eye(4)
    n = len(local)
    m = np.zeros((2 * n, 16 * n))
    for j, (_, sin_part, cos_part) in enumerate(local):
        m[j, 16 * j:16 * (j + 1)] = cos_part.ravel()
        m[n + j, 16 * j:16 * (j + 1)] = sin_part.ravel()
    bias = np.concatenate([const.ravel() for const, _, _ in local])
    site = fixed @ np.append(chain.site_pos, 1.0)
    return m, bias, np.stack(points), site.reshape(4, 1)


def _levi_civita(n: int) -> np.ndarray:
    """(n·n, 3): the flattened outer product a bᵀ of two n-vectors (first 3
    entries used) times this is a × b."""
    e = np.zeros((n * n, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        e[i * n + j, k], e[j * n + i, k] = 1.0, -1.0
    return e


def _cross(b: _Builder, a: str, v: str, lead: list[int], n: int) -> str:
    """a × v over the last axis of two (N, *lead, n) values (n >= 3; entries past 3 ignored)."""
    outer = b("mul", b("reshape", a, shape=lead + [n, 1]), b("reshape", v, shape=lead + [1, n]))
    return b("matmul", b("reshape", outer, shape=lead + [n * n]), _levi_civita(n))


def _dls(b: _Builder, env: Any, q: str, dx: str, damping: float, free: str | None = None) -> str:
    """`spaces.discrete.cartesian_to_joint` at joint angles q (N, nu) for
    displacements dx (N, 3): dq = Jᵀ(JJᵀ + λ²I)⁻¹dx in env units, the whole
    vector scaled down if a joint would exceed its step; `free` (N, nu): 1
    for the joints the solve may move, 0 for the others."""
    m, bias, points, site = _chain_constants(env)
    n = env.action_size
    local = b("reshape", b("gemm", b("concat", b("cos", q), b("sin", q), axis=1), m, bias), shape=[n, 4, 4])
    frame = b("slice", local, axis=1, start=0, stop=1)
    frames = [frame]
    for j in range(1, n):
        frame = b("matmul", frame, b("slice", local, axis=1, start=j, stop=j + 1))
        frames.append(frame)
    axes_anchors = b("matmul", b("concat", *frames, axis=1), points)  # (N, J, 4, 2), world frame
    ee = b("matmul", frame, site)  # (N, 1, 4, 1)
    lever = b("sub", ee, b("slice", axes_anchors, axis=3, start=1, stop=2))
    axis = b("slice", axes_anchors, axis=3, start=0, stop=1)
    jac_t = _cross(b, axis, lever, [n], 4)  # (N, J, 3): column j of the Jacobian, u_j × (ee − p_j)
    if free is not None:
        jac_t = b("mul", jac_t, b("reshape", free, shape=[n, 1]))
    jjt = b("add", b("matmul", b("transpose", jac_t, perm=[0, 2, 1]), jac_t), damping**2 * np.eye(3))
    inv, det = _adjugate(b, jjt)
    y = b("matmul", b("reshape", dx, shape=[1, 3]), inv)  # (N, 1, 3): (adj(A) dx)ᵀ
    dq = b("reshape", b("matmul", jac_t, b("reshape", y, shape=[3, 1])), shape=[n])
    cmd = b("div", b("div", dq, b("reshape", det, shape=[1])), np.asarray(env.step_size))
    peak = b("max", b("reducemax", b("abs", cmd), axis=-1), np.float32(1.0))
    return b("div", cmd, peak)


def _adjugate(b: _Builder, a: str) -> tuple[str, str]:
    """(adj(A)ᵀ, det A) of (N, 3, 3) A: row k of adj(A)ᵀ is row k+1 × row k+2,
    so A⁻¹ dx = adj(A) dx / det, with no solve op (ONNX has none)."""
    nxt = b("gather", a, np.array([1, 2, 0]), axis=1)
    after = b("gather", a, np.array([2, 0, 1]), axis=1)
    adj_t = _cross(b, nxt, after, [3], 3)
    det = b("reducesum", b("mul", b("slice", a, axis=1, start=0, stop=1), b("slice", adj_t, axis=1, start=0, stop=1)),
            axis=-1)
    return adj_t, det  # det (N, 1, 1)


# --------------------------------------------------------------- metadata
# feature -> (who supplies it, what it is); "task" and "planner" features are
# the robot side's to supply, "joints" ones come from the arm's readings,
# "derived" ones are computed from those, "policy" from the last action
FEATURES: dict[str, tuple[str, str]] = {
    "qpos": ("joints", "joint angles (rad) q: (q - joint_mid) / joint_half_range, in [-1, 1] over each range"),
    "qvel": ("joints", "joint velocities (rad/s) v: tanh(v / velocity_obs_scale)"),
    "ee": ("derived", "end-effector site position (m, base frame; forward kinematics of q) / workspace_radius"),
    "target": ("task", "reach target position (m, base frame) / workspace_radius"),
    "to_target": ("derived", "(target - ee) / workspace_radius"),
    "distance": ("derived", "|target - ee| / workspace_radius"),
    "prev_action": ("policy", "the action this policy returned at the previous control step (zeros at the start)"),
    "to_target_fine": ("derived", "tanh((target - ee) / target_fine_scale), elementwise"),
    "qpos_turn": ("joints", "(sin q, cos q) of each joint whose range spans more than a full turn, in joint order"),
    "obstacle_position": ("task", "per obstacle slot (slot-major, xyz): centre - ee (m) / workspace_radius; "
                                  "zeros for an empty slot"),
    "obstacle_half_axis": ("task", "per slot (slot-major, xyz): box half-extents or capsule half-axis (m) / "
                                   "workspace_radius; zeros for an empty slot"),
    "obstacle_radius": ("task", "per slot: sphere or capsule radius (m) / workspace_radius; zero for an empty slot"),
    "obstacle_active": ("task", "per slot: 1 if the slot holds an obstacle, else 0"),
    "nearest_obstacle": ("derived", "the obstacle_position entry of the slot with the smallest clearance"),
    "clearance": ("derived", "the arm's smallest clearance to any obstacle (m), clip(c, 0, s) / s, "
                             "s = clearance_obs_scale"),
    "link_clearance": ("derived", "per link capsule: its smallest clearance to an obstacle, scaled as clearance"),
    "self_clearance": ("derived", "per checked link pair: their clearance, scaled as clearance"),
    "plan": ("planner", "per lookahead k of track_lookahead (k-major, nu each): clip((plan(t + k) - q_target) / "
                        "(k * action_scale), -2, 2); plan(t) is the planned joint target at control step t, "
                        "q_target the joint targets commanded so far"),
    "plan_left": ("planner", "1 - min(t, plan_length) / plan_length: the fraction of the plan's duration left"),
}


def _observation_meta(env: Any) -> dict:
    """Feature name -> its slice of the newest frame, who supplies it and what it is."""
    cfg = env.config
    features = {}
    for name, s in env.observation_layout.items():
        source, text = FEATURES.get(name, ("derived", "see armjax.envs.reach.observation"))
        features[name] = {"slice": [s.start, s.stop], "source": source, "description": text}
    constants = {
        "joint_mid": np.asarray((env.joint_high + env.joint_low) / 2).tolist(),
        "joint_half_range": np.asarray((env.joint_high - env.joint_low) / 2).tolist(),
        "workspace_radius": float(env.workspace_radius), "velocity_obs_scale": cfg.velocity_obs_scale,
        "clearance_obs_scale": cfg.clearance_obs_scale, "target_fine_scale": cfg.target_fine_scale,
    }
    if "plan" in features:
        constants["track_lookahead"] = list(cfg.track.lookahead)
    return {"history": cfg.robust.history, "frame_size": env.frame_size,
            "frames": "newest first: frame k is observation[k * frame_size:(k + 1) * frame_size]",
            "constants": constants, "features": features}


def _after_action(run: Run) -> list[str]:
    """What the simulator did with the action that a driver must do too."""
    cfg, steps = run.env.config, []
    if getattr(run.env, "bank", None) is not None and cfg.track.feedforward:
        steps.append("track.feedforward: applied = clip(share * action + clip((plan(t + 1) - q_target) / "
                     f"action_scale, -1, 1), -1, 1), share = {cfg.track.residual} until the plan's last target, "
                     f"then falling to 0 over track.fade={cfg.track.fade} steps")
    guard = cfg.self_collision.guard
    if guard is not None:
        steps.append(f"self_collision.guard: a new q_target that brings two links within {guard} m of each "
                     "other, and closer than the current targets have them, is not applied")
    if run.space.name in POSE_SPACES:
        steps.append("the Cartesian decode is linearised at the observed joint angles (the simulator's at the "
                     "commanded targets, which lead them by a step or two while moving)")
    return steps


def policy_meta(run: Run) -> dict:
    """What travels with an exported policy (JSON-able)."""
    env = run.env
    cfg = env.config
    return {
        "format_version": numpy_policy.FORMAT_VERSION,
        "env": run.config.env.name, "action_space": run.space.name,
        "observation_size": int(env.observation_size), "action_size": int(env.action_size),
        "ctrl_dt": float(cfg.ctrl_dt),
        # rad of joint-target change per unit of action
        "action_scale": [float(v) * cfg.ctrl_dt for v in env.velocity_limits],
        "joint_range": np.asarray(env.model.jnt_range).tolist(),
        "command": "every ctrl_dt: q_target = clip(q_target + action * action_scale, joint_range)",
        "after_action": _after_action(run),
        "exact_commands": run.space.name in EXACT_SPACES,
        "observation": _observation_meta(env),
    }


# ----------------------------------------------------------- ONNX lowering
_ONNX_UNARY = {"tanh": "Tanh", "relu": "Relu", "sigmoid": "Sigmoid", "cos": "Cos", "sin": "Sin", "abs": "Abs"}
_ONNX_BINARY = {"add": "Add", "sub": "Sub", "mul": "Mul", "div": "Div", "max": "Max", "gemm": "Gemm",
                "matmul": "MatMul", "gather": "Gather", "concat": "Concat"}


def _lower(op: Op, const: Callable[[Any, type], str]) -> list:
    """One op as ONNX nodes; each mirrors its entry of `numpy_policy.OPS`."""
    from onnx import helper

    kind, ins, out, a = op
    node = helper.make_node
    if kind in _ONNX_UNARY:
        return [node(_ONNX_UNARY[kind], list(ins), [out])]
    if kind in _ONNX_BINARY:
        attrs = {"axis": a["axis"]} if "axis" in a else {}
        return [node(_ONNX_BINARY[kind], list(ins), [out], **attrs)]
    if kind == "elu":
        return [node("Elu", list(ins), [out], alpha=1.0)]
    if kind == "step":
        ge = f"{out}_ge"
        return [node("GreaterOrEqual", [ins[0], const(0.0, np.float32)], [ge]),
                node("Cast", [ge], [out], to=1)]  # 1: FLOAT
    if kind == "clip":
        return [node("Clip", [ins[0], const(a["lo"], np.float32), const(a["hi"], np.float32)], [out])]
    if kind == "argmax":  # the first of equal maxima, as np.argmax and jnp.argmax
        return [node("ArgMax", list(ins), [out], axis=a["axis"], keepdims=0, select_last_index=0)]
    if kind == "select":
        eq, col = f"{out}_eq", f"{out}_col"
        return [node("Equal", [ins[0], const(a["value"], np.int64)], [eq]),
                node("Unsqueeze", [eq, const([1], np.int64)], [col]), node("Where", [col, ins[1], ins[2]], [out])]
    if kind == "reducemax":
        return [node("ReduceMax", list(ins), [out], axes=[a["axis"]], keepdims=1)]
    if kind == "reducesum":
        return [node("ReduceSum", [ins[0], const([a["axis"]], np.int64)], [out], keepdims=1)]
    if kind == "reshape":
        return [node("Reshape", [ins[0], const([-1] + list(a["shape"]), np.int64)], [out])]
    if kind == "slice":
        starts, ends, axes = (const([a[k]], np.int64) for k in ("start", "stop", "axis"))
        return [node("Slice", [ins[0], starts, ends, axes], [out])]
    if kind == "transpose":
        return [node("Transpose", list(ins), [out], perm=list(a["perm"]))]
    raise ValueError(f"op {kind!r} has no ONNX lowering; known: {', '.join(numpy_policy.OPS)}")


def program_to_onnx(program: Program):
    """An op list as an `onnx.ModelProto` (opset 17), its metadata under the key "armjax"."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    extra: dict[str, np.ndarray] = {}

    def const(value: Any, dtype: type) -> str:
        name = f"k{len(extra)}"
        extra[name] = np.asarray(value, dtype)
        return name

    nodes = [n for op in program.ops for n in _lower(op, const)]
    inits = [numpy_helper.from_array(v, k) for k, v in {**program.consts, **extra}.items()]
    meta = program.meta
    graph = helper.make_graph(
        nodes, "armjax_policy",
        [helper.make_tensor_value_info(INPUT, TensorProto.FLOAT, ["batch", meta["observation_size"]])],
        [helper.make_tensor_value_info(OUTPUT, TensorProto.FLOAT, ["batch", meta["action_size"]])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="armjax",
                              ir_version=IR_VERSION)
    # the whole metadata as JSON, and the keys a model viewer shows at a glance
    props = {"armjax": json.dumps(meta), "env": meta["env"], "action_space": meta["action_space"],
             "observation_size": str(meta["observation_size"]), "action_size": str(meta["action_size"])}
    onnx.helper.set_model_props(model, props)
    onnx.checker.check_model(model)
    return model


# ----------------------------------------------------------------- files
def onnx_model(run: Run):
    """The deterministic policy of a loaded run as an `onnx.ModelProto`."""
    return program_to_onnx(policy_program(run))


def export_onnx(run: Run, path: Path | str) -> Path:
    import onnx

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(onnx_model(run), str(path))
    return path


def export_numpy(run: Run, path: Path | str) -> Path:
    """One `.npz` (weights, ops, metadata) that `NumpyPolicy` runs with NumPy alone."""
    return numpy_policy.save(policy_program(run), path)


# ------------------------------------------------------------- checking
class Check(NamedTuple):
    """An exported file against JAX on a set of observations."""

    path: Path
    observations: int
    max_abs_gap: float  # over every action component, batched and one-at-a-time calls
    exact: bool  # the space's commands must be equal (table rows), else within `tolerance`
    tolerance: float
    ok: bool

    def line(self) -> str:
        want = "equal" if self.exact else f"<= {self.tolerance:g}"
        return (f"{self.path}: max |exported - jax| over {self.observations} observations {self.max_abs_gap:.2e} "
                f"(needs {want}): {'ok' if self.ok else 'MISMATCH'}")


def verify(run: Run, path: Path | str, observations: np.ndarray, singles: int = 16) -> Check:
    """`path` (.onnx or .npz) against the JAX policy on `observations` (N, obs_size):
    table-row spaces must give equal commands, the others agree within TOLERANCE
    (TOLERANCES where a space has its own).
    The first `singles` observations also go through the one-at-a-time call."""
    policy = load_policy(path)
    obs = np.asarray(observations, np.float32)
    want = _jax_actions(run, obs)
    got = policy.batch(obs)
    one = np.stack([policy(o) for o in obs[:singles]]) if singles and len(obs) else got[:0]
    gap = max(float(np.max(np.abs(got - want), initial=0.0)),
              float(np.max(np.abs(one - want[: len(one)]), initial=0.0)))
    exact = run.space.name in EXACT_SPACES
    finite = bool(np.isfinite(got).all() and np.isfinite(one).all())
    tolerance = TOLERANCES.get(run.space.name, TOLERANCE)
    ok = finite and (gap == 0.0 if exact else gap <= tolerance)
    return Check(Path(path), len(obs), gap if finite else float("nan"), exact, tolerance, ok)


def onnx_gap(run: Run, path: Path | str, observations: np.ndarray) -> float:
    """Largest |ONNX − JAX| action component over `observations` (onnxruntime on the CPU)."""
    return verify(run, path, observations, singles=0).max_abs_gap


def _pose_state(env: Any, obs: np.ndarray) -> State:
    """A state at the observations' joint angles, for decoders that read the arm's pose."""
    mid = np.asarray((env.joint_high + env.joint_low) / 2, np.float32)
    half = np.asarray((env.joint_high - env.joint_low) / 2, np.float32)
    q = obs[:, env.observation_layout["qpos"]] * half + mid
    zeros = jnp.zeros(len(obs))
    phys = PhysicsState(qpos=jnp.asarray(q), qvel=jnp.zeros_like(q), ctrl=jnp.asarray(q[:, : env.action_size]))
    return State(physics=phys, obs=jnp.asarray(obs), reward=zeros, done=zeros, truncation=zeros, metrics={}, info={})


def _jax_actions(run: Run, observations: np.ndarray) -> np.ndarray:
    """The JAX policy's deterministic commands, decoded at the observed pose where the space needs one."""
    obs = np.asarray(observations, np.float32)
    state = _pose_state(run.env, obs) if run.space.name in POSE_SPACES else None
    return np.asarray(run.trainer.act(run.params, run.obs_stats, jnp.asarray(obs), None, state))


def exported_success(run: Run, policy: NumpyPolicy | OnnxPolicy | Path | str, episodes: int = 1000,
                     seed: int = scenes.HELDOUT_SEED) -> dict:
    """The held-out scenes `scenes.evaluate_run(run, episodes)` plays, played with
    the exported policy's actions (its `batch`, called back from the compiled
    rollout each step); the same summary."""
    if isinstance(policy, (str, Path)):
        policy = load_policy(policy)
    env = run.env

    def host(obs: np.ndarray) -> np.ndarray:
        return np.asarray(policy.batch(np.asarray(obs, np.float32)), np.float32)

    def act(states: State, key: jax.Array) -> jax.Array:
        shape = jax.ShapeDtypeStruct((states.obs.shape[0], env.action_size), jnp.float32)
        return jax.pure_callback(host, shape, states.obs)

    held_out = scenes.scene_set(env, episodes, seed)
    out = jax.jit(lambda s, k: scenes.play(env, act, s, k))(held_out, jax.random.PRNGKey(seed + 1))
    return scenes.summarize(out, held_out)
