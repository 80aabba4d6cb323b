"""Deployment: a trained policy as an ONNX graph, and a safety filter for its commands.

    python -m armjax deploy export runs/foo -o policy.onnx   # writes and verifies the graph
    python -m armjax deploy safety runs/foo --min-clearance 0 0.01   # held-out scenes, filter off / on

The ONNX graph is the deterministic policy of a run: raw observation
(N, obs_size) → action (N, 6) in [−1, 1], with the observation normalizer,
actor trunk and head inside, and then what turns the head into joint
commands: for `continuous`/`continuous_tanh` the mean (squashed) and the
clip the environment applies; for the categorical spaces (`joint_steps`,
`flat_discrete`) the arg-max action's row of its command table; for
`multi_discrete` each joint's arg-max bin value. An action is a joint-target
increment in units of the joint's velocity limit × control period; those
constants, the joint limits and the observation size travel in the model's
metadata.

The safety filter (`safety_filter`) is a pure function over one env state and
its command, for the compiled loop or a robot-side check. It replaces a
non-finite command by "hold", and shortens a command whose joint targets
would bring the arm nearer than `min_clearance` to an obstacle or the table
(the analytic capsule distances the environment uses) to the longest of a
few fractions of it that does not: one that keeps the margin, or at least
does not shrink it. Holding (fraction 0) always qualifies.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from armjax import geometry, normalize
from armjax.artifacts import Run
from armjax.envs.base import Env, State

CONTINUOUS_SPACES = ("continuous", "continuous_tanh")
# one categorical whose action indexes a fixed table of joint commands
TABLE_SPACES = ("joint_steps", "flat_discrete")
EXPORTABLE_SPACES = CONTINUOUS_SPACES + TABLE_SPACES + ("multi_discrete",)
ONNX_ACTIVATIONS = ("tanh", "relu", "elu", "silu")
OPSET = 17


# ------------------------------------------------------------------ ONNX export
def _policy_layers(run: Run) -> tuple[list[tuple[np.ndarray, np.ndarray]], str]:
    """The actor's dense layers (kernel, bias), trunk then head, and the trunk activation."""
    if run.space.name not in EXPORTABLE_SPACES:
        raise ValueError(f"action_space={run.space.name!r} cannot be exported to ONNX; "
                         f"exportable: {', '.join(EXPORTABLE_SPACES)}")
    act = run.trainer.config.activation
    if act not in ONNX_ACTIVATIONS:
        raise ValueError(f"ppo.activation={act!r} cannot be exported to ONNX; exportable: {', '.join(ONNX_ACTIVATIONS)}")
    p = jax.device_get(run.params)["params"]
    trunk = p["actor"]
    layers = [(np.asarray(trunk[f"Dense_{i}"]["kernel"]), np.asarray(trunk[f"Dense_{i}"]["bias"]))
              for i in range(len(trunk))]
    head = p["policy_head"]["Dense_0"]
    layers.append((np.asarray(head["kernel"]), np.asarray(head["bias"])))
    return layers, act


def onnx_model(run: Run):
    """The deterministic policy of a loaded run (`armjax.artifacts.load_run`) as an `onnx.ModelProto`."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    layers, act = _policy_layers(run)
    obs_size = run.env.observation_size
    nodes, inits = [], []

    def const(name: str, value: np.ndarray, dtype: type = np.float32) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, dtype), name))
        return name

    x = "obs"
    stats = jax.device_get(run.obs_stats)
    if run.trainer.config.normalize_observations and float(stats.count) > 0:
        # the normalizer's own statistics and clip (RunningStats.normalize)
        nodes += [
            helper.make_node("Sub", [x, const("obs_mean", stats.mean)], ["centered"]),
            helper.make_node("Div", ["centered", const("obs_std", jax.device_get(stats.std))], ["scaled"]),
            helper.make_node("Clip", ["scaled", const("lo_clip", np.float32(-normalize.CLIP)),
                                      const("hi_clip", np.float32(normalize.CLIP))], ["normalized"]),
        ]
        x = "normalized"
    for i, (kernel, bias) in enumerate(layers):
        last = i == len(layers) - 1
        out = "head" if last else f"h{i}"
        nodes.append(helper.make_node("Gemm", [x, const(f"W{i}", kernel), const(f"b{i}", bias)],
                                      [out if last else f"z{i}"]))
        if not last:
            nodes += _activation_nodes(act, f"z{i}", out)
        x = out
    nodes += _command_nodes(run, x, const)

    graph = helper.make_graph(
        nodes, "armjax_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", obs_size])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", run.env.action_size])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="armjax")
    env_cfg = run.env.config
    meta = {
        "env": run.config["env"]["name"],
        "action_space": run.space.name,
        "observation_size": str(obs_size),
        "ctrl_dt": str(env_cfg.ctrl_dt),
        # rad of joint-target change per unit of action
        "action_scale": json.dumps([float(v) * env_cfg.ctrl_dt for v in env_cfg.velocity_limits]),
        "joint_range": json.dumps(np.asarray(run.env.model.jnt_range).tolist()),
    }
    onnx.helper.set_model_props(model, meta)
    onnx.checker.check_model(model)
    return model


def _activation_nodes(act: str, z: str, out: str) -> list:
    """The trunk's activation as ONNX nodes: `out = act(z)`."""
    from onnx import helper

    if act == "tanh":
        return [helper.make_node("Tanh", [z], [out])]
    if act == "relu":
        return [helper.make_node("Relu", [z], [out])]
    if act == "elu":
        return [helper.make_node("Elu", [z], [out], alpha=1.0)]
    return [helper.make_node("Sigmoid", [z], [f"{z}_sigmoid"]), helper.make_node("Mul", [z, f"{z}_sigmoid"], [out])]  # silu


def _command_nodes(run: Run, head: str, const: Callable[..., str]) -> list:
    """Nodes from the head's output `head` to "action", the joint commands (N, nu)."""
    from onnx import helper

    space, nu = run.space, run.env.action_size
    if space.name in CONTINUOUS_SPACES:
        nodes = []
        if space.name == "continuous_tanh":
            nodes.append(helper.make_node("Tanh", [head], ["squashed"]))
            head = "squashed"
        return nodes + [helper.make_node("Clip", [head, const("lo1", np.float32(-1)), const("hi1", np.float32(1))],
                                         ["action"])]
    # ArgMax keeps the first of equal maxima, as jnp.argmax does
    if space.name in TABLE_SPACES:
        table = np.asarray(space.decode(jnp.arange(space.num_actions), run.env, None))  # (actions, nu)
        return [helper.make_node("ArgMax", [head], ["index"], axis=1, keepdims=0),
                helper.make_node("Gather", [const("command_table", table), "index"], ["action"], axis=0)]
    # multi_discrete: the head's nu·K logits, joint-major
    return [helper.make_node("Reshape", [head, const("logit_shape", [-1, nu, space.bins], np.int64)], ["logits"]),
            helper.make_node("ArgMax", ["logits"], ["bin"], axis=2, keepdims=0),
            helper.make_node("Gather", [const("bin_values", np.asarray(space.values)), "bin"], ["action"], axis=0)]


def export_onnx(run: Run, path: Path | str) -> Path:
    import onnx

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(onnx_model(run), str(path))
    return path


def onnx_gap(run: Run, path: Path | str, observations: np.ndarray) -> float:
    """Largest |ONNX − JAX| action component over `observations` (onnxruntime on the CPU)."""
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(["action"], {"obs": np.asarray(observations, np.float32)})[0]
    want = _jax_actions(run, observations)
    return float(np.max(np.abs(got - want)))


def _jax_actions(run: Run, observations: np.ndarray) -> np.ndarray:
    return np.asarray(run.trainer.act(run.params, run.obs_stats, jnp.asarray(observations)))


# --------------------------------------------------------------- safety filter
@dataclasses.dataclass(frozen=True)
class SafetyConfig:
    min_clearance: float = 0.01  # m between the commanded arm and obstacles / table
    # tried longest first; the last must be 0 (hold), which always qualifies
    fractions: tuple[float, ...] = (1.0, 0.5, 0.25, 0.0)

    def __post_init__(self):
        if not self.fractions or self.fractions[-1] != 0.0:
            raise ValueError(f"fractions={self.fractions}: the last must be 0.0 (hold)")
        if self.min_clearance < 0:
            raise ValueError(f"min_clearance={self.min_clearance}: must be ≥ 0")


def safety_filter(env: Env, config: SafetyConfig = SafetyConfig()) -> Callable[[State, jax.Array], tuple]:
    """`(state, action) -> (safe action, flags)` for one env (vmap for a batch).

    flags: `nonfinite` (the command was replaced by hold) and `fraction`
    (the part of the command let through; < 1 where it was shortened).
    """
    fractions = jnp.asarray(config.fractions, jnp.float32)

    def check(state: State, action: jax.Array) -> tuple[jax.Array, dict]:
        finite = jnp.isfinite(action).all()
        action = jnp.clip(jnp.where(finite, action, 0.0), -1.0, 1.0)
        ctrl = state.physics.ctrl
        obstacles = state.info.get("obstacles")
        targets = jax.vmap(lambda f: env.commanded(ctrl, f * action))(fractions)
        margins = jax.vmap(lambda q: env.collision_margin(q, obstacles))(targets)
        own = jax.vmap(env.self_clearance)(targets)
        now, own_now = margins[-1], own[-1]  # the last fraction holds the current targets
        # the world's margin kept (or not shrunk), and the links kept apart (or not closer)
        ok = geometry.keeps_clear(margins, now, config.min_clearance) & geometry.keeps_clear(own, own_now, 0.0)
        fraction = fractions[jnp.argmax(ok)]
        return fraction * action, {"nonfinite": ~finite, "fraction": fraction}

    return check


def filtered_actor(env: Env, act: Callable, config: SafetyConfig = SafetyConfig()) -> Callable:
    """`act(states, key)` (`armjax.evaluate.make_actor`) with every command through the filter."""
    check = jax.vmap(safety_filter(env, config))

    def safe(states: State, key: jax.Array) -> jax.Array:
        return check(states, act(states, key))[0]

    return safe
