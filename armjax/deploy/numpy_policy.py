"""An exported policy on the robot side: the op list, its NumPy interpreter, and two runtimes.

    policy = NumpyPolicy("policy.npz")     # NumPy alone
    policy = OnnxPolicy("policy.onnx")     # onnxruntime, one thread
    action = policy(obs)                   # (obs_size,) float32 -> (nu,), env action units
    policy.meta["observation"]["features"] # what to feed, feature by feature

This module imports nothing but NumPy and the standard library (OnnxPolicy
loads onnxruntime when it is built), so a robot computer can copy this one
file next to the `.npz` and run the policy without JAX, Flax or armjax.

The exporter (`armjax.deploy.export`) writes the policy once as a `Program`:
a short list of ops over batched arrays (N, ...), with named constants.
Both the ONNX graph and the interpreter below are made from that list, so
the two cannot drift apart. `OPS` defines every op by the NumPy code that
runs it; the ONNX lowering in the exporter mirrors each entry.

The interpreter binds a program to one batch size: every value gets a
buffer allocated once, reshapes and slices become views of their input's
buffer, and every remaining op becomes a few `out=` NumPy calls, so a call
allocates nothing and costs a loop over prepared calls.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

FORMAT_VERSION = 1
INPUT, OUTPUT = "obs", "action"
_PROGRAM_KEY, _CONST_PREFIX = "program.json", "const/"

Step = Callable[[], Any]


class Op(NamedTuple):
    """`output = kind(*inputs, **attrs)`; inputs name values or constants."""

    kind: str
    inputs: tuple[str, ...]
    output: str
    attrs: dict


class Program(NamedTuple):
    """A policy as ops from the raw observation ("obs", (N, obs_size)) to "action" (N, nu)."""

    ops: tuple[Op, ...]
    consts: dict[str, np.ndarray]
    meta: dict


# ----------------------------------------------------------------- the op set
# Each binder gets the input arrays (buffers of the bound batch, or
# constants) and the op's attributes, and returns (output array, steps):
# the output computed once, which becomes its buffer, and the zero-argument
# calls that recompute it in place. A view op returns no steps.
def _unary(ufunc: np.ufunc) -> Callable:
    def bind(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
        out = ufunc(ins[0])
        # out positional: a keyword costs the call a dict
        return out, [functools.partial(ufunc, ins[0], out)]

    return bind


# np.clip's ufunc (maximum, then minimum, NaN kept) as one call; the pair of calls where NumPy does not expose it
_CLIP = getattr(getattr(np, "_core", getattr(np, "core", None)), "umath", None)
_CLIP = getattr(_CLIP, "clip", None)


def _fitted(x: Any, shape: tuple) -> Any:
    """A constant (read-only, `bind` marks them) broadcast to `shape` once: a
    ufunc over two arrays of one shape skips the broadcasting set-up, half
    its cost on these sizes. Buffers, and scalars, as they are."""
    if isinstance(x, np.ndarray) and not x.flags.writeable and x.shape != shape and x.ndim:
        return np.ascontiguousarray(np.broadcast_to(x, shape))
    return x


def _binary(ufunc: np.ufunc) -> Callable:
    def bind(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
        out = np.asarray(ufunc(ins[0], ins[1]))
        ins = [_fitted(x, out.shape) for x in ins]
        # np.maximum/np.minimum take out only as a keyword
        if ufunc in (np.maximum, np.minimum):
            return out, [functools.partial(ufunc, ins[0], ins[1], out=out)]
        return out, [functools.partial(ufunc, ins[0], ins[1], out)]

    return bind


def _gemm(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
    x, w, b = ins
    out = np.dot(x, w) + b
    return out, [functools.partial(np.dot, x, w, out), functools.partial(np.add, out, _fitted(b, out.shape), out)]


def _matmul(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
    out = np.matmul(ins[0], ins[1])
    return out, [functools.partial(np.matmul, ins[0], ins[1], out)]


def _clip(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
    # max then min, as jnp.clip: NaN stays NaN
    lo, hi = np.float32(attrs["lo"]), np.float32(attrs["hi"])
    out = np.minimum(np.maximum(ins[0], lo), hi)
    if _CLIP is not None:
        return out, [functools.partial(_CLIP, ins[0], lo, hi, out)]
    return out, [functools.partial(np.maximum, ins[0], lo, out=out), functools.partial(np.minimum, out, hi, out=out)]


def _sigmoid(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
    # 1/2 + tanh(x/2)/2: the logistic without exp's overflow for large |x|
    x, half = ins[0], np.float32(0.5)
    out = half + half * np.tanh(x * half)
    return out, [functools.partial(np.multiply, x, half, out), functools.partial(np.tanh, out, out),
                 functools.partial(np.multiply, out, half, out), functools.partial(np.add, out, half, out)]


def _elu(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
    # max(x, 0) + expm1(min(x, 0)): exactly x above 0, and no overflow there
    x, zero = ins[0], np.float32(0)
    neg = np.expm1(np.minimum(x, zero))
    out = np.maximum(x, zero) + neg
    return out, [functools.partial(np.minimum, x, zero, out=neg), functools.partial(np.expm1, neg, neg),
                 functools.partial(np.maximum, x, zero, out=out), functools.partial(np.add, out, neg, out)]


def _argmax(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
    # np.argmax keeps the first of equal maxima, as jnp.argmax and ONNX ArgMax do
    out = np.argmax(ins[0], axis=attrs["axis"])
    return out, [functools.partial(np.argmax, ins[0], axis=attrs["axis"], out=out)]


def _gather(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
    data, index = ins
    out = np.take(data, index, axis=attrs["axis"])
    # mode="clip": an out= take without the bounds-checking copy (indices come from argmax or are constant)
    return out, [functools.partial(np.take, data, index, attrs["axis"], out, "clip")]


def _select(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
    """where(index == value, a, b), the index (N,) broadcast over the rows."""
    index, a, b = ins
    chosen = np.equal(index, attrs["value"])[:, None]
    out = np.where(chosen, a, b).astype(np.float32)
    return out, [functools.partial(np.equal, index[:, None], attrs["value"], chosen),
                 functools.partial(np.copyto, out, b), functools.partial(np.copyto, out, a, where=chosen)]


def _concat(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
    out = np.concatenate(ins, axis=attrs["axis"])
    return out, [functools.partial(np.concatenate, ins, attrs["axis"], out)]


def _reduce(ufunc: np.ufunc) -> Callable:
    def bind(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
        out = ufunc.reduce(ins[0], axis=attrs["axis"], keepdims=True)
        return out, [functools.partial(ufunc.reduce, ins[0], attrs["axis"], None, out, True)]

    return bind


def _view(make: Callable[[np.ndarray, dict], np.ndarray]) -> Callable:
    def bind(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
        out = make(ins[0], attrs)
        if np.shares_memory(out, ins[0]):
            return out, []
        # the input's layout forced a copy: redo it each call
        buf = np.array(out)
        return buf, [lambda: np.copyto(buf, make(ins[0], attrs))]

    return bind


def _reshape(x: np.ndarray, attrs: dict) -> np.ndarray:
    return x.reshape((x.shape[0],) + tuple(attrs["shape"]))


def _slice(x: np.ndarray, attrs: dict) -> np.ndarray:
    index = [slice(None)] * x.ndim
    index[attrs["axis"]] = slice(attrs["start"], attrs["stop"])
    return x[tuple(index)]


def _transpose(x: np.ndarray, attrs: dict) -> np.ndarray:
    return x.transpose(attrs["perm"])


def _step(ins: list, attrs: dict) -> tuple[np.ndarray, list[Step]]:
    """1.0 where x >= 0, else 0.0 (a mask that multiplies)."""
    x = ins[0]
    mask, out = np.empty(x.shape, bool), np.empty(x.shape, np.float32)

    def run() -> None:
        np.greater_equal(x, np.float32(0), mask)
        np.copyto(out, mask)

    run()
    return out, [run]


# kind -> binder; the ONNX lowering (armjax.deploy.export) has one entry per kind
OPS: dict[str, Callable] = {
    "tanh": _unary(np.tanh), "relu": lambda ins, a: _binary(np.maximum)([ins[0], np.float32(0)], a),
    "elu": _elu, "sigmoid": _sigmoid, "cos": _unary(np.cos), "sin": _unary(np.sin), "abs": _unary(np.abs),
    "add": _binary(np.add), "sub": _binary(np.subtract), "mul": _binary(np.multiply), "div": _binary(np.divide),
    "max": _binary(np.maximum), "gemm": _gemm, "matmul": _matmul, "clip": _clip, "argmax": _argmax,
    "gather": _gather, "select": _select, "concat": _concat, "reducemax": _reduce(np.maximum),
    "reducesum": _reduce(np.add), "reshape": _view(_reshape), "slice": _view(_slice),
    "transpose": _view(_transpose), "step": _step,
}


# ------------------------------------------------------------- interpreter
def bind(program: Program, batch: int) -> tuple[np.ndarray, np.ndarray, list[Step]]:
    """(input buffer (batch, obs_size), output buffer (batch, nu), steps):
    write observations into the input, call every step in order, read the output."""
    size = int(program.meta["observation_size"])
    values: dict[str, np.ndarray] = {INPUT: np.zeros((batch, size), np.float32)}
    for name, const in program.consts.items():
        values[name] = const.view()
        values[name].flags.writeable = False  # a constant: `_fitted` may lay it out to its op's shape
    steps: list[Step] = []
    # bind-time values come from a zero observation: nothing there is undefined,
    # but a division may still see a zero in a program of someone else's making
    with np.errstate(all="ignore"):
        for op in program.ops:
            if op.kind not in OPS:
                raise ValueError(f"op {op.kind!r} is not in this interpreter's op set; known: {', '.join(OPS)}")
            out, more = OPS[op.kind]([values[name] for name in op.inputs], op.attrs)
            values[op.output] = out
            steps += more
    return values[INPUT], values[OUTPUT], steps


def run(program: Program, observations: np.ndarray) -> np.ndarray:
    """The program on a batch of observations (N, obs_size) -> actions (N, nu)."""
    obs = np.asarray(observations, np.float32)
    x, y, steps = bind(program, obs.shape[0])
    np.copyto(x, obs)
    for step in steps:
        step()
    return y.copy()


# -------------------------------------------------------------- the file
def save(program: Program, path: Path | str) -> Path:
    """One `.npz`: the constants, and the ops and metadata as JSON."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format_version": FORMAT_VERSION, "meta": program.meta,
           "ops": [[op.kind, list(op.inputs), op.output, op.attrs] for op in program.ops]}
    arrays = {_CONST_PREFIX + k: v for k, v in program.consts.items()}
    with path.open("wb") as f:
        np.savez(f, **{_PROGRAM_KEY: np.array(json.dumps(doc))}, **arrays)
    return path


def load(path: Path | str) -> Program:
    with np.load(Path(path), allow_pickle=False) as f:
        if _PROGRAM_KEY not in f.files:
            raise ValueError(f"{path} is not an exported armjax policy (no {_PROGRAM_KEY})")
        doc = json.loads(str(f[_PROGRAM_KEY]))
        consts = {k[len(_CONST_PREFIX):]: f[k] for k in f.files if k.startswith(_CONST_PREFIX)}
    if doc["format_version"] != FORMAT_VERSION:
        raise ValueError(f"{path}: format_version {doc['format_version']}; this reader reads {FORMAT_VERSION}")
    ops = tuple(Op(kind, tuple(ins), out, attrs) for kind, ins, out, attrs in doc["ops"])
    return Program(ops, consts, doc["meta"])


# ------------------------------------------------------------- runtimes
class NumpyPolicy:
    """An exported `.npz` policy in NumPy: `policy(obs (obs_size,)) -> (nu,)`."""

    def __init__(self, path: Path | str):
        self.program = load(path)
        self.meta: dict = self.program.meta
        x, y, steps = bind(self.program, 1)
        self._x, self._y, self._steps = x[0], y[0], tuple(steps)
        self._batches: dict[int, tuple] = {}

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        np.copyto(self._x, obs)
        for step in self._steps:
            step()
        return self._y.copy()

    def batch(self, observations: np.ndarray) -> np.ndarray:
        """(N, obs_size) -> (N, nu); each batch size is bound once."""
        obs = np.asarray(observations, np.float32)
        if obs.shape[0] not in self._batches:
            self._batches[obs.shape[0]] = bind(self.program, obs.shape[0])
        x, y, steps = self._batches[obs.shape[0]]
        np.copyto(x, obs)
        for step in steps:
            step()
        return y.copy()


class OnnxPolicy:
    """An exported `.onnx` policy in ONNX Runtime on one CPU thread: `policy(obs) -> (nu,)`.

    A single observation runs through buffers bound to the InferenceSession once
    (I/O binding), so a call copies the observation in and the action out.
    """

    def __init__(self, path: Path | str):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self._session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        props = self._session.get_modelmeta().custom_metadata_map
        if "armjax" not in props:
            raise ValueError(f"{path} carries no armjax metadata: not exported by armjax.deploy")
        self.meta: dict = json.loads(props["armjax"])
        x = np.zeros((1, int(self.meta["observation_size"])), np.float32)
        y = np.zeros((1, int(self.meta["action_size"])), np.float32)
        binding = self._session.io_binding()
        binding.bind_input(INPUT, "cpu", 0, np.float32, list(x.shape), x.ctypes.data)
        binding.bind_output(OUTPUT, "cpu", 0, np.float32, list(y.shape), y.ctypes.data)
        self._buffers = (x, y)  # the bound memory: kept alive with the InferenceSession
        self._x, self._y = x[0], y[0]
        # the C InferenceSession's own call where this onnxruntime has it: the Python
        # wrapper's checks cost more than the small graph
        c_session, c_binding = getattr(self._session, "_sess", None), getattr(binding, "_iobinding", None)
        if c_session is not None and c_binding is not None:
            self._run = functools.partial(c_session.run_with_iobinding, c_binding, ort.RunOptions())
        else:
            self._run = functools.partial(self._session.run_with_iobinding, binding)
        self._names = [OUTPUT]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        np.copyto(self._x, obs)
        self._run()
        return self._y.copy()

    def batch(self, observations: np.ndarray) -> np.ndarray:
        """(N, obs_size) -> (N, nu)."""
        return self._session.run(self._names, {INPUT: np.asarray(observations, np.float32)})[0]


def load_policy(path: Path | str) -> NumpyPolicy | OnnxPolicy:
    """The runtime for an exported file, by its suffix (.npz or .onnx)."""
    suffix = Path(path).suffix
    if suffix == ".npz":
        return NumpyPolicy(path)
    if suffix == ".onnx":
        return OnnxPolicy(path)
    raise ValueError(f"{path}: exported policies end in .npz (NumPy) or .onnx; got {suffix!r}")


def describe(meta: dict, names: Sequence[str] | None = None) -> str:
    """The observation layout as lines `start:stop  name  description`, for a driver author."""
    features = meta["observation"]["features"]
    rows = [f"{f['slice'][0]:4d}:{f['slice'][1]:<4d} {name:20s} {f['description']}"
            for name, f in features.items() if names is None or name in names]
    return "\n".join(rows)
