"""A trained policy as an ONNX graph: raw observation in, joint commands out.

    python -m armjax deploy export runs/foo -o policy.onnx   # writes and verifies the graph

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
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from armjax import normalize
from armjax.artifacts import Run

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
