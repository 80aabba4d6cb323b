"""The host loop of a training run: prepare, compile, loop, finish.

Everything here sits outside the compiled core. It calls the jitted
`trainer.iterate(state, chunk)` repeatedly and does the I/O between calls:
metrics to JSONL and TensorBoard, a progress bar, Orbax checkpoints, and the
final evaluation, into a run directory (`armjax.artifacts`). Nothing is
written before the config is valid and the programs compiled; a new run
that fails to start leaves no directory behind. Ctrl-C checkpoints and
stops; a diverged run stops at its last good checkpoint.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import shutil
import signal
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

from armjax import artifacts, checkpoint, parallel
from armjax.compile_cache import enable_compile_cache
from armjax.config import TrainConfig, build, to_dict
from armjax.envs.base import Env
from armjax.evaluate import evaluate, jit_evaluation
from armjax.ppo import Trainer, TrainState
from armjax.render import render_policy_video
from armjax.spaces.base import ActionSpace

# a run stops when an iteration's loss, gradient norm or parameters are not
# finite, or when more than this fraction of its actions were NaN/inf for
# this many iterations in a row
NAN_ACTION_FRACTION, NAN_ACTION_ITERATIONS = 0.01, 3


class Diverged(RuntimeError):
    """Training produced non-finite numbers; the message names the last good checkpoint."""


class Interrupted(Exception):
    """Ctrl-C: the run was checkpointed and stopped; the message says how to continue."""


class Finished(Exception):
    """`resume=` of a run that has already trained to its end; the message says how to extend it."""


@dataclasses.dataclass
class Training:
    """A run being trained: what `prepare` and `compile_programs` set up for `loop`."""

    cfg: TrainConfig
    run_dir: Path
    resume: bool
    primary: bool  # the process that writes files other than checkpoints
    t_start: float
    created: bool = False  # this start made the run directory (removed if the start fails)
    env: Env | None = None
    space: ActionSpace | None = None
    trainer: Trainer | None = None
    chunk: int = 1
    total_iters: int = 1
    ckpt_every: int = 1
    state: TrainState | None = None
    warm: TrainState | None = None  # init_from's parameters, checked before compiling
    iterate: Callable | None = None
    evaluate_program: Future | None = None
    pool: ThreadPoolExecutor | None = None
    times: dict[str, float] = dataclasses.field(default_factory=dict)


def schedule(cfg: TrainConfig) -> tuple[int, int, int]:
    """(iterations per compiled call, iterations in all, checkpoint interval)."""
    iterations = cfg.ppo.num_iterations
    chunk = max(1, min(cfg.chunk_iterations, iterations))
    total = math.ceil(iterations / chunk) * chunk
    return chunk, total, max(chunk, math.ceil(cfg.checkpoint_every / chunk) * chunk)


def prepare(cfg: TrainConfig) -> Training:
    """The run's directory and schedule (nothing is written yet): a new
    run's, or `resume=`'s (`compose` gives its saved config, continued)."""
    t_start = time.perf_counter()
    if not isinstance(cfg, TrainConfig):
        raise TypeError(f"train() takes a TrainConfig (armjax.config.compose([...])), not {type(cfg).__name__}")
    parallel.initialize_distributed(cfg.distributed)
    # with several processes (hosts) every one runs this function; the
    # first alone writes files other than checkpoints (Orbax coordinates those)
    primary = jax.process_index() == 0
    if cfg.resume:
        s = Training(cfg, Path(cfg.resume), True, primary, t_start)
        s.chunk, s.total_iters, s.ckpt_every = schedule(cfg)
        done = checkpoint.steps(s.run_dir / "checkpoints")
        at = done[-1] if done else 0
        if at >= s.total_iters:
            steps = cfg.ppo.total_env_steps
            raise Finished(f"{s.run_dir} has finished: {at} iterations of {steps:.4g} env steps. To train on, "
                           f"resume with more steps: python train.py resume={s.run_dir} "
                           f"ppo.total_env_steps=<more than {steps:.4g}>")
        # an extended run may resume between chunks: whole chunks must end at the end
        s.chunk = max(k for k in range(1, s.chunk + 1) if (s.total_iters - at) % k == 0)
        s.ckpt_every = max(s.chunk, math.ceil(cfg.checkpoint_every / s.chunk) * s.chunk)
        return s
    if jax.process_count() > 1 and not cfg.run_name:
        raise ValueError("run_name=null with several processes: name the run, so that every process "
                         "writes to the same run directory")
    if cfg.init_from and not (Path(cfg.init_from) / "checkpoints").exists():
        raise FileNotFoundError(f"init_from={cfg.init_from}: no checkpoints there")
    name = cfg.run_name or f"{cfg.env.name}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    run_dir = Path(cfg.runs_dir) / name
    if (run_dir / "checkpoints").exists():
        raise FileExistsError(f"{run_dir} already holds a run; use resume={run_dir} or another run_name")
    s = Training(dataclasses.replace(cfg, run_name=name), run_dir, False, primary, t_start)
    s.chunk, s.total_iters, s.ckpt_every = schedule(cfg)
    return s


def compile_programs(s: Training) -> None:
    """Builds the trainer and compiles its programs side by side, from the
    state's shapes alone: training here, init and then the final evaluation
    on a worker (on an accelerator the evaluation's compile may run on into
    training, whose host cores are idle). `init_from` is checked first."""
    cfg = s.cfg
    enable_compile_cache(cfg.compile_cache)
    s.env, s.space, s.trainer = build(cfg)
    key = jax.random.PRNGKey(cfg.seed)
    traced_init = jax.jit(s.trainer.init).trace(key)
    shapes = traced_init.out_info
    if cfg.init_from and not s.resume:
        s.warm = artifacts.warm_start(shapes, Path(cfg.init_from))
    s.pool = ThreadPoolExecutor(1)
    init = s.pool.submit(lambda: jax.block_until_ready(traced_init.lower().compile()(key)))
    lower = lowerings(s.env, s.trainer, cfg, shapes, s.chunk)
    if cfg.eval_episodes > 0:  # 0 skips the final evaluation (and its compile)
        s.evaluate_program = s.pool.submit(lambda: lower["evaluate"]().compile())
    t0 = time.perf_counter()
    lowered = lower["iterate"]()
    # tracing and lowering run in Python on every start; XLA's compile is
    # what a persistent-cache hit saves
    s.times["trace_s"] = time.perf_counter() - t0
    s.iterate = lowered.compile()
    s.times["compile_s"] = time.perf_counter() - t0
    s.state = init.result()


def lowerings(env: Env, trainer: Trainer, cfg: TrainConfig, shapes: Any, chunk: int) -> dict[str, Callable[[], Any]]:
    """`{"evaluate", "iterate"}`: each program a start compiles besides
    `init`, as a call that traces and lowers it from the state's `shapes`."""
    # the evaluation runs on one device, from host copies of the (replicated) policy
    policy = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), (shapes.params, shapes.obs_stats))
    evaluate = jit_evaluation(env, trainer, cfg.eval_episodes)
    iterate = jax.jit(trainer.iterate, static_argnums=1, donate_argnums=0)
    return {"evaluate": lambda: evaluate.lower(*policy, _eval_key(cfg)),
            "iterate": lambda: iterate.lower(shapes, chunk)}


def _eval_key(cfg: TrainConfig) -> jax.Array:
    return jax.random.PRNGKey(cfg.eval_seed)


def restore(s: Training, mngr: Any) -> int | None:
    """The state from the run's newest intact checkpoint (resume) or another
    run's policy (`init_from`); the iteration the logs continue from, if resumed."""
    if s.resume:
        if not checkpoint.steps(s.run_dir / "checkpoints"):
            return 0  # killed before its first checkpoint: it starts again
        state, _, skipped = checkpoint.restore_valid(mngr, s.state)
        artifacts.report_skipped(skipped)
        s.state = parallel.place_like(state, s.state)
        return int(s.state.iteration)
    if s.warm is not None:
        s.state = parallel.place_like(s.state.replace(params=s.warm.params, obs_stats=s.warm.obs_stats), s.state)
    return None


def start(s: Training) -> tuple[Any, int | None]:
    """The run directory, its config and the restored state: (manager, resumed at)."""
    if s.primary:
        s.created = not s.run_dir.exists()
        artifacts.write_config(s.run_dir, to_dict(s.cfg))
    mngr = checkpoint.manager(s.run_dir / "checkpoints")
    try:
        return mngr, restore(s, mngr)
    except BaseException:
        mngr.close()
        raise


def _rows(metrics: dict, start_iteration: int, wall: float) -> list[dict]:
    """One row per iteration; `wall` is when the chunk was done, since the loop began."""
    m = {k: np.asarray(v) for k, v in jax.device_get(metrics).items()}
    return [{"iteration": start_iteration + i + 1, "wall_s": round(wall, 3), **{k: float(v[i]) for k, v in m.items()}}
            for i in range(len(m["env_steps"]))]


class Progress:
    """The progress bar (tqdm) and the metrics log, fed one chunk's rows at a time."""

    def __init__(self, s: Training, log: artifacts.MetricsLog | None, start_iter: int):
        self.log, self.last, self.t_last = log, {}, 0.0
        self.steps = s.trainer.config.steps_per_iteration
        self.bar = None
        if s.primary and s.cfg.progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=s.total_iters * self.steps, initial=start_iter * self.steps, unit="step",
                            unit_scale=True, dynamic_ncols=True, desc="train", smoothing=0.3)

    def write(self, rows: list[dict]) -> None:
        """Logs a chunk's rows; each gets the chunk's env steps per second of wall-clock."""
        wall = rows[-1]["wall_s"]
        sps = len(rows) * self.steps / max(wall - self.t_last, 1e-9)
        self.t_last = wall
        rows = [{**r, "env_steps_per_s": round(sps)} for r in rows]
        if self.log is not None:
            self.log.write(rows)
        self.last = rows[-1]
        if self.bar is not None:
            self.bar.update(len(rows) * self.steps)
            self.bar.set_postfix(sps=f"{sps:,.0f}", ret=f"{self.last['episode_return']:.2f}",
                                 succ=f"{self.last['success_rate']:.3f}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.log is not None:
            self.log.close()


class Guard:
    """Finds the first sign of divergence in logged rows: a non-finite loss,
    gradient norm or parameter, or sustained NaN/inf actions."""

    WATCHED = ("policy_loss", "value_loss", "grad_norm")

    def __init__(self, steps_per_iteration: int):
        self.steps, self.nan_streak = steps_per_iteration, 0

    def check(self, rows: list[dict]) -> str | None:
        for r in rows:
            bad = [k for k in self.WATCHED if k in r and not math.isfinite(r[k])]
            if r.get("nonfinite_params", 0) > 0:
                bad.append(f"{int(r['nonfinite_params'])} parameters")
            if bad:
                return f"iteration {r['iteration']}: non-finite {', '.join(bad)}"
            self.nan_streak = self.nan_streak + 1 if r["nan_actions"] > NAN_ACTION_FRACTION * self.steps else 0
            if self.nan_streak >= NAN_ACTION_ITERATIONS:
                return (f"iteration {r['iteration']}: NaN/inf actions in more than {NAN_ACTION_FRACTION:.0%} of the "
                        f"steps for {NAN_ACTION_ITERATIONS} iterations")
        return None


def _ready(tree: Any) -> bool:
    return all(x.is_ready() for x in jax.tree.leaves(tree) if isinstance(x, jax.Array))


def loop(s: Training, mngr: Any, progress: Progress) -> int:
    """Trains to the end in chunks, checkpointing every `ckpt_every` iterations; the last iteration.

    A chunk's rows are logged once the next chunk is dispatched (fetching
    them waits for the device, and writing them no longer stalls it), stamped
    with the time the chunk was first seen done, checkpoints included. Rows reach the log before a
    checkpoint of their iterations does, and are checked for divergence
    before it: a diverged state is never checkpointed.
    """
    guard = Guard(s.trainer.config.steps_per_iteration)
    it = first = int(s.state.iteration)
    t_loop, queue = time.perf_counter(), []  # unlogged chunks: (metrics, first iteration, time seen done)
    s.times["checkpoint_s"] = 0.0

    def flush(keep: int = 0) -> None:
        while len(queue) > keep:
            metrics, first, done_at = queue[0]
            jax.block_until_ready(metrics)
            rows = _rows(metrics, first, (done_at or time.perf_counter()) - t_loop)
            queue.pop(0)
            progress.write(rows)
            problem = guard.check(rows)
            if problem is not None:
                raise Diverged(_diverged_message(s, mngr, problem))

    try:
        with StopRequest() as stop:
            while it < s.total_iters and not stop.requested:
                s.state, metrics = s.iterate(s.state)
                # a host backend may have run the whole chunk inside the call
                queue.append((metrics, it, time.perf_counter() if _ready(metrics) else None))
                it += s.chunk
                flush(keep=1)
                if (it - first) % s.ckpt_every == 0 or it >= s.total_iters:
                    flush()
                    t = time.perf_counter()
                    checkpoint.save(mngr, it, s.state, wait=False)
                    s.times["checkpoint_s"] += time.perf_counter() - t
        if stop.requested:
            _interrupted(s, mngr, flush)
    except KeyboardInterrupt:  # a second Ctrl-C: at once, from wherever it came
        _interrupted(s, mngr, flush)
    s.times["train_s"] = time.perf_counter() - t_loop - s.times["checkpoint_s"]
    return it


class StopRequest:
    """Ctrl-C while training: the first one ends the run after the chunk in
    flight, checkpointed; a second one raises KeyboardInterrupt at once."""

    def __init__(self):
        self.requested, self._previous = False, None

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():  # signals reach the main thread only
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("\nstopping after this chunk (Ctrl-C again to stop at once)", file=sys.stderr)

    def __exit__(self, *exc: Any) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def _interrupted(s: Training, mngr: Any, flush: Callable[[], None]) -> None:
    """Ctrl-C: every finished chunk logged, the state checkpointed, one line.

    Rows past the checkpoint (when the interrupt came inside the call that
    held the state) are cut from the log again on resume."""
    flush()
    if not any(isinstance(x, jax.Array) and x.is_deleted() for x in jax.tree.leaves(s.state)):
        it = int(s.state.iteration)
        if it not in mngr.all_steps():
            checkpoint.save(mngr, it, s.state, wait=True)
    checkpoint.wait(mngr)
    raise Interrupted(f"interrupted: the last checkpoint is iteration {mngr.latest_step()} in {s.run_dir}; "
                      f"continue with python train.py resume={s.run_dir}") from None


def _diverged_message(s: Training, mngr: Any, problem: str) -> str:
    checkpoint.wait(mngr)
    last = mngr.latest_step()
    where = (f"the last good checkpoint is {s.run_dir / 'checkpoints' / str(last)} (iteration {last}); continue "
             f"from it with a lower learning rate: python train.py env={s.cfg.env.name} "
             f"init_from={s.run_dir} ppo.learning_rate=<lower>") if last is not None else "no checkpoint was written"
    return f"training diverged at {problem}; {where}"
def finish(s: Training) -> dict | None:
    """The final evaluation (eval.json) and video of the trained policy."""
    t = time.perf_counter()
    result = None
    policy = jax.device_get((s.state.params, s.state.obs_stats))
    if s.evaluate_program is not None:
        result = evaluate(s.env, s.trainer, *policy, _eval_key(s.cfg), s.cfg.eval_episodes,
                          s.evaluate_program.result())
        if s.primary:
            (s.run_dir / "eval.json").write_text(json.dumps(result, indent=2) + "\n")
    s.times["eval_s"] = time.perf_counter() - t
    t = time.perf_counter()
    if s.cfg.video and s.primary:
        run = artifacts.Run(s.cfg, s.env, s.space, s.trainer, s.state, *policy, s.run_dir)
        render_policy_video(run, s.run_dir / "video.mp4")
    s.times["video_s"] = time.perf_counter() - t
    return result


def train(cfg: TrainConfig) -> dict:
    """Runs (or resumes) a training run; returns its summary.

    Raises `Finished` for a run already trained to its end, `Interrupted`
    after Ctrl-C (checkpointed) and `Diverged` when training went non-finite.
    """
    s = prepare(cfg)
    try:
        compile_programs(s)
        mngr, resumed_at = start(s)
    except BaseException:
        if s.created:  # a new run that never started leaves nothing behind
            shutil.rmtree(s.run_dir, ignore_errors=True)
        if s.pool is not None:
            s.pool.shutdown(wait=False, cancel_futures=True)
        raise
    s.times["setup_s"] = time.perf_counter() - s.t_start
    start_iter = int(s.state.iteration)
    progress = Progress(s, artifacts.MetricsLog(s.run_dir, resumed_at) if s.primary else None, start_iter)
    try:
        it = loop(s, mngr, progress)
    finally:
        progress.close()
        t = time.perf_counter()
        checkpoint.wait(mngr)
        mngr.close()
        s.times["checkpoint_s"] = s.times.get("checkpoint_s", 0.0) + time.perf_counter() - t
        s.pool.shutdown(wait=False, cancel_futures=True)
    result = finish(s)
    summary = _summary(s, it, start_iter, resumed_at, progress.last, result)
    if s.primary:
        (s.run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _summary(s: Training, it: int, start_iter: int, resumed_at: int | None, last: dict, result: dict | None) -> dict:
    pc, t = s.trainer.config, s.times
    return {
        "run_dir": str(s.run_dir),
        "env": s.cfg.env.name,
        "physics": s.env.physics.name,
        "action_space": s.space.name,
        "num_envs": pc.num_envs,
        "devices": len(parallel.state_devices(s.state)),
        "iterations": it,
        "env_steps": int(s.state.env_steps),
        # setup: config, model, env, network init and the compiles (wall);
        # compile: the training program's, which overlaps the rest of setup
        # (trace: its tracing and lowering, which a cache hit does not save)
        **{k: round(t[k], 2) for k in ("setup_s", "compile_s", "trace_s", "train_s", "checkpoint_s", "eval_s",
                                      "video_s") if k in t},
        "env_steps_per_s": round((it - start_iter) * pc.steps_per_iteration / max(t["train_s"], 1e-9)),
        "total_s": round(time.perf_counter() - s.t_start, 2),
        "resumed_at_iteration": resumed_at,
        "final_training_success": last.get("success_rate"),
        "eval": result,
    }


def print_summary(s: dict) -> None:
    lines = [
        f"run           {s['run_dir']}",
        f"task          {s['env']}  physics={s['physics']}  action_space={s['action_space']}  envs={s['num_envs']}",
        f"env steps     {s['env_steps']:,} in {s['iterations']} iterations"
        + (f" (resumed at {s['resumed_at_iteration']})" if s["resumed_at_iteration"] is not None else ""),
        f"time          setup {s['setup_s']:.1f} s (compile {s['compile_s']:.1f} s, tracing "
        f"{s.get('trace_s', 0.0):.1f} s of it)   train {s['train_s']:.1f} s   "
        f"checkpoints {s['checkpoint_s']:.1f} s   eval {s['eval_s']:.1f} s"
        + (f"   video {s['video_s']:.1f} s" if s.get("video_s") else "") + f"   (total {s['total_s']:.1f} s)",
        f"throughput    {s['env_steps_per_s']:,} env steps/s (rollout + update)",
    ]
    if s["eval"] is None:
        lines.append("eval          skipped (eval_episodes=0)")
    else:
        det = s["eval"]["deterministic"]
        lines.append(f"eval ({det['episodes']} episodes)   success    collision   final dist mean / p95   length")
        for mode in ("deterministic", "stochastic"):
            e = s["eval"][mode]
            lines.append(
                f"  {mode:14s}  {e['success_rate']:7.1%}    {e['collision_rate']:7.1%}    "
                f"{e['final_distance_mean'] * 100:6.2f} / {e['final_distance_p95'] * 100:5.2f} cm    "
                f"{e['episode_length_mean']:5.1f}")
    print("\n".join(lines))
