"""What a training run leaves on disk, and how to read it back.

    runs/<name>/config.yaml  metrics.jsonl  tb/  checkpoints/  eval.json  summary.json  [video.mp4]

`config.yaml` is the resolved config the run was built from, so `load_run`
rebuilds the same environment, action space and trainer and restores the
newest checkpoint into them. The host loop (`armjax.runner`) writes these
files; evaluation, rendering, scene sets and deployment read them.

config.yaml, eval.json and summary.json are written whole or not at all
(`armjax.rundir.write_atomic`); metrics.jsonl is appended to, and a line a
kill or a power cut left half-written is cut off when the run resumes.
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import sys
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np
import yaml
from flax import serialization

from armjax import checkpoint, config, robots, rundir
from armjax.config import TrainConfig, build
from armjax.envs.base import Env
from armjax.normalize import RunningStats
from armjax.ppo import Trainer, TrainState
from armjax.spaces.base import ActionSpace


class Run(NamedTuple):
    """A trained (or training) run: its config, task, policy and latest state."""

    config: TrainConfig
    env: Env
    space: ActionSpace
    trainer: Trainer
    state: TrainState | None
    params: Any
    obs_stats: RunningStats
    directory: Path | None


def read_config(run_dir: Path) -> TrainConfig:
    """A run's config.yaml, in whatever layout it was written (`armjax.envs.nested_run`)."""
    path = Path(run_dir) / "config.yaml"
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} is not a run directory (no config.yaml)")
    return config.load(path)


def write_config(run_dir: Path, options: dict) -> None:
    """`options` (a config's plain form, `armjax.config.to_dict`) as the run's config.yaml."""
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    rundir.write_atomic(Path(run_dir) / "config.yaml", yaml.safe_dump(options, sort_keys=False))


ROBOT_REPORT = "robot.txt"


def write_robot_report(run_dir: Path, env: Env) -> str | None:
    """The run's arm as `python -m armjax robot` reports it (joints, limits,
    capsules, checked pairs, chain support), kept beside its config: what the
    policy was trained on. None for an env without an arm."""
    c = env.config
    if getattr(c, "robot", None) is None:
        return None
    # the ACM the env was built with, read again only where self-collision is off
    checked = getattr(getattr(env, "self_collision", None), "acm", None) or robots.acm(c.robot, env.model)
    text = robots.report(c.robot, env.model, checked, tuple(env.velocity_limits))
    rundir.write_atomic(Path(run_dir) / ROBOT_REPORT, text + "\n")
    return text


def write_json(path: Path, doc: Any) -> None:
    """`doc` as an indented JSON file, written whole (eval.json, summary.json)."""
    rundir.write_atomic(Path(path), json.dumps(doc, indent=2) + "\n")


def parse_rows(text: str) -> tuple[list[dict], list[int]]:
    """metrics.jsonl's rows, and the (1-based) numbers of the lines that are
    not whole rows: the last one when a write was cut short, any a power cut
    left as zeros. A last line without its newline is such a line."""
    rows, bad = [], []
    lines = text.split("\n")
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line) if number < len(lines) else None  # no newline after it: unfinished
        except ValueError:
            row = None
        if isinstance(row, dict) and "iteration" in row:
            rows.append(row)
        else:
            bad.append(number)
    return rows, bad


def read_metrics(run_dir: Path) -> dict[str, np.ndarray]:
    """A run's metrics.jsonl as columns: {"env_steps": array, "success_rate": array, ...}.
    A line being written (a running run) or cut short is left out."""
    rows, _ = parse_rows((Path(run_dir) / "metrics.jsonl").read_text())
    return {k: np.array([r[k] for r in rows]) for k in rows[0]} if rows else {}


def load_run(run_dir: Path) -> Run:
    """A finished or running run's environment, policy and latest checkpoint."""
    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    if not checkpoint.steps(run_dir / "checkpoints"):
        raise FileNotFoundError(f"{run_dir} holds no checkpoint yet")
    env, space, trainer = build(cfg, devices=1)  # any device count's checkpoints fit one
    template = jax.jit(trainer.init)(jax.random.PRNGKey(cfg.seed))
    with contextlib.closing(checkpoint.manager(run_dir / "checkpoints")) as mngr:
        state, _, skipped = checkpoint.restore_valid(mngr, template)
    report_skipped(skipped)
    return Run(cfg, env, space, trainer, state, state.params, state.obs_stats, run_dir)


def report_skipped(skipped: list[tuple[int, str]]) -> None:
    """One line per damaged checkpoint that a restore passed over."""
    for step, why in skipped:
        print(f"warning: checkpoint {step} skipped: {why}", file=sys.stderr)


class MetricsLog:
    """metrics.jsonl (one line per PPO iteration) plus TensorBoard scalars.

    Opened for a resumed run at `resume_iteration`, both are cut back to it:
    rows past it were lost with the killed run and will be trained again, so
    a resumed run's logs equal an uninterrupted run's (TensorBoard's events
    are written anew from the kept rows). A line that is not a whole row (a
    write cut short by a kill, a full disk or a power cut) is dropped then,
    with one line saying so. Every write is flushed, so a killed run loses no
    logged row; the cut-back file replaces the old one whole.
    """

    def __init__(self, directory: Path, resume_iteration: int | None = None):
        self.path = directory / "metrics.jsonl"
        kept = []
        if resume_iteration is not None and self.path.exists():
            kept, bad = parse_rows(self.path.read_text(errors="replace"))
            kept = [r for r in kept if r["iteration"] <= resume_iteration]
            if bad:
                print(f"{self.path}: {_lines(bad)} not a whole row (a write cut short by a kill, a full disk "
                      f"or a power cut): cut off; {len(kept)} rows kept, up to the checkpoint", file=sys.stderr)
        rundir.write_atomic(self.path, "".join(json.dumps(r) + "\n" for r in kept))
        self._file = self.path.open("a")
        self._tb = None
        try:
            from tensorboardX import SummaryWriter
        except ImportError:  # pragma: no cover
            return
        self._tb_dir = directory / "tb"
        shutil.rmtree(self._tb_dir, ignore_errors=True)
        with rundir.with_filename(self._tb_dir):
            self._tb = SummaryWriter(str(self._tb_dir))
            self._scalars(kept)

    def _scalars(self, rows: list[dict]) -> None:
        for row in rows:
            for k, v in row.items():
                # non-finite values stay in metrics.jsonl; TensorBoard would warn on each
                if k not in ("iteration", "env_steps") and math.isfinite(v):
                    self._tb.add_scalar(k, v, int(row["env_steps"]))
        self._tb.flush()

    def write(self, rows: list[dict]) -> None:
        with rundir.with_filename(self.path):
            for row in rows:
                self._file.write(json.dumps(row) + "\n")
            self._file.flush()
        if self._tb is not None:
            with rundir.with_filename(self._tb_dir):
                self._scalars(rows)

    def close(self) -> None:
        try:
            with rundir.with_filename(self.path):
                self._file.close()
        finally:
            if self._tb is not None:
                tb, self._tb = self._tb, None
                with rundir.with_filename(self._tb_dir):
                    tb.close()


def _lines(numbers: list[int]) -> str:
    shown = ", ".join(map(str, numbers[:3])) + (f" and {len(numbers) - 3} more" if len(numbers) > 3 else "")
    return f"line {shown} is" if len(numbers) == 1 else f"lines {shown} are"


def _fit(name: str, want: Any, have: np.ndarray, source: Path) -> np.ndarray:
    """A source parameter shaped like `want` (an array or ShapeDtypeStruct)."""
    want_shape, have = tuple(np.shape(want)), np.asarray(have)
    if have.shape == want_shape:
        return have.astype(want.dtype)
    # an input layer's kernel (in, out): the source's inputs come first
    if have.ndim == 2 and len(want_shape) == 2 and have.shape[1] == want_shape[1] and have.shape[0] < want_shape[0]:
        out = np.zeros(want_shape, want.dtype)
        out[: have.shape[0]] = have
        return out
    raise ValueError(f"init_from={source}: parameter {name} has shape {have.shape} there and {want_shape} here")


def _fit_stats(stats: dict, size: int, source: Path) -> RunningStats:
    """The source's observation normalizer for an observation of `size`."""
    mean, m2 = np.asarray(stats["mean"]), np.asarray(stats["m2"])
    count = float(np.asarray(stats["count"]))
    if mean.shape[0] > size:
        raise ValueError(f"init_from={source}: observation size {mean.shape[0]} there, {size} here")
    if mean.shape[0] < size:
        # the new features' statistics are unknown; a capped count lets the
        # running normalizer take them up within a few iterations
        var = m2 / max(count, 1.0)
        count = min(count, 1e5)
        full_var = np.ones(size, np.float32)
        full_var[: mean.shape[0]] = var
        full_mean = np.zeros(size, np.float32)
        full_mean[: mean.shape[0]] = mean
        mean, m2 = full_mean, full_var * count
    f32 = jax.numpy.float32
    return RunningStats(count=jax.numpy.asarray(count, f32), mean=jax.numpy.asarray(mean, f32),
                        m2=jax.numpy.asarray(m2, f32))


def warm_start(state: TrainState, source: Path) -> TrainState:
    """`state` with the parameters and observation normalizer of run `source`.

    `state` may be the abstract state (`jax.ShapeDtypeStruct` leaves), so an
    incompatible source is found before anything compiles. Arrays of equal
    shape are copied. A source whose observation is a prefix of this run's
    (a reach policy started on the obstacle task, whose first 28 features are
    the reach features) is embedded: the first layer's extra input rows start
    at zero, so the warm-started policy first acts exactly as the source did,
    and the normalizer keeps the source's statistics for the shared features
    (unit variance for the new ones). Anything else of a different shape is
    an error naming it.
    """
    source = Path(source)
    if not (source / "checkpoints").exists():
        raise FileNotFoundError(f"init_from={source}: no checkpoints there")
    with contextlib.closing(checkpoint.manager(source / "checkpoints")) as mngr:
        restored = mngr.restore(mngr.latest_step(), args=checkpoint.ocp.args.StandardRestore())
    target = serialization.to_state_dict(state.params)
    flat = jax.tree_util.tree_flatten_with_path(target)[0]
    src = dict(jax.tree_util.tree_flatten_with_path(restored["params"])[0])
    missing = [jax.tree_util.keystr(p) for p, _ in flat if p not in src]
    if missing:
        raise ValueError(f"init_from={source}: parameters {missing[:3]} missing there (another network?)")
    leaves = [_fit(jax.tree_util.keystr(p), x, src[p], source) for p, x in flat]
    params = serialization.from_state_dict(
        state.params, jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(target), leaves))
    obs_stats = _fit_stats(restored["obs_stats"], int(np.shape(state.obs_stats.mean)[0]), source)
    return state.replace(params=params, obs_stats=obs_stats)
