"""The host loop of a training run: prepare, compile, loop, finish.

Everything here sits outside the compiled core. It calls the jitted
`trainer.iterate(state, chunk)` repeatedly and does the I/O between calls:
metrics to JSONL and TensorBoard, a progress bar, Orbax checkpoints, and the
final evaluation, into a run directory (`armjax.artifacts`). Nothing is
written before the config is valid and the programs compiled; a new run
that fails to start leaves no directory behind. The run directory is
locked first (`armjax.rundir`): one process writes it at a time. Ctrl-C,
SIGTERM and SIGUSR1 checkpoint and stop; a diverged run stops at its last
good checkpoint; a write the disk refuses (full, read-only, quota) stops with
one line naming the file, the newest intact checkpoint and how to resume.
"""

from __future__ import annotations

import dataclasses
import datetime
import errno
import hashlib
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable

import jax
import mujoco
import numpy as np
from jax.experimental import multihost_utils

from armjax import artifacts, checkpoint, parallel, rundir
from armjax.compile_cache import enable_compile_cache, jitted, trace
from armjax.config import TrainConfig, build, to_dict
from armjax.envs.base import Env
from armjax.evaluate import evaluate, evaluation, evaluation_options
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
    """A stop signal (Ctrl-C, SIGTERM, SIGUSR1): the run was checkpointed and
    stopped; the message says how to continue. Exit with `exit_code`."""

    def __init__(self, signum: int, message: str | None = None):
        super().__init__(*(() if message is None else (message,)))
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum  # the shell's convention: 130 for SIGINT, 143 for SIGTERM


class WriteFailed(Exception):
    """The storage refused a write (full, read-only, over quota); the message
    names the file, the newest intact checkpoint and the resume command."""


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
    lock: rundir.RunLock | None = None  # the primary's, held from `prepare` to the end
    stop: "StopRequest | None" = None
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
    """The run's directory, locked, and its schedule: a new run's, or
    `resume=`'s (`compose` gives its saved config, continued). A new run's
    directory and its lock are all it writes; a failed start removes them."""
    t_start = time.perf_counter()
    if not isinstance(cfg, TrainConfig):
        raise TypeError(f"train() takes a TrainConfig (armjax.config.compose([...])), not {type(cfg).__name__}")
    parallel.initialize_distributed(cfg.distributed)
    # with several processes (hosts) every one runs this function; the
    # first alone writes files other than checkpoints (Orbax coordinates those)
    primary = jax.process_index() == 0
    if cfg.resume:
        run_dir = Path(cfg.resume)
        # a run moved or renamed since it was started (another machine, another
        # folder): its config.yaml, written anew at the start, says where it is now
        cfg = dataclasses.replace(cfg, runs_dir=str(run_dir.parent), run_name=run_dir.name)
        s = Training(cfg, run_dir, True, primary, t_start)
        s.chunk, s.total_iters, s.ckpt_every = schedule(cfg)
        done = checkpoint.steps(s.run_dir / "checkpoints")
        at = done[-1] if done else 0
        if at >= s.total_iters and checkpoint.damage(s.run_dir / "checkpoints", at):
            # finished, but its last checkpoint is damaged: resumed from the one
            # before it (`restore` sets the damaged one aside, one line)
            at = done[-2] if len(done) > 1 else 0
        if at >= s.total_iters:
            steps = cfg.ppo.total_env_steps
            raise Finished(f"{s.run_dir} has finished: {at} iterations of {steps:.4g} env steps. To train on, "
                           f"resume with more steps: python train.py resume={s.run_dir} "
                           f"ppo.total_env_steps=<more than {steps:.4g}>")
        # an extended run may resume between chunks: whole chunks must end at the end
        s.chunk = max(k for k in range(1, s.chunk + 1) if (s.total_iters - at) % k == 0)
        s.ckpt_every = max(s.chunk, math.ceil(cfg.checkpoint_every / s.chunk) * s.chunk)
        s.lock = rundir.RunLock(s.run_dir).acquire() if primary else None
        return s
    if jax.process_count() > 1 and not cfg.run_name:
        raise ValueError("run_name=null with several processes: name the run, so that every process "
                         "writes to the same run directory")
    if cfg.init_from and not (Path(cfg.init_from) / "checkpoints").exists():
        raise FileNotFoundError(f"init_from={cfg.init_from}: no checkpoints there")
    name = cfg.run_name or f"{cfg.env.name}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    if not primary:  # the primary claims the directory; Orbax's saves are collective
        s = Training(cfg, Path(cfg.runs_dir) / name, False, primary, t_start)
        s.chunk, s.total_iters, s.ckpt_every = schedule(cfg)
        return s
    run_dir, created = rundir.claim(Path(cfg.runs_dir), name, fixed=cfg.run_name is not None)
    s = Training(dataclasses.replace(cfg, run_name=run_dir.name if cfg.run_name is None else name), run_dir,
                 False, primary, t_start, created=created)
    s.chunk, s.total_iters, s.ckpt_every = schedule(cfg)
    try:
        s.lock = rundir.RunLock(run_dir).acquire()
        if (run_dir / "checkpoints").exists():
            raise FileExistsError(f"{run_dir} already holds a run; use resume={run_dir} or another run_name")
    except BaseException:
        _abandon(s)
        raise
    return s


def _abandon(s: Training) -> None:
    """A start that failed: a directory it made goes (while still locked), then the lock."""
    if s.created:
        shutil.rmtree(s.run_dir, ignore_errors=True)
        s.created = False
    if s.lock is not None:
        s.lock.release()


@dataclasses.dataclass(frozen=True)
class Programs:
    """What a start builds and compiles: kept for the next start of the same
    programs in this process (a sweep's jobs, a notebook's runs, a resume),
    which then traces and compiles nothing."""

    env: Env
    space: ActionSpace
    trainer: Trainer
    shapes: Any  # the training state's
    init: Callable
    iterate: Callable
    evaluate: Future | None


KEEP_PROGRAMS = 4  # the newest starts' programs this process keeps
_kept: dict[str, Programs] = {}


def program_key(cfg: TrainConfig, chunk: int) -> str:
    """What the programs depend on: the settings `build` and the evaluation
    read, the content of every file the task's settings name (an edited
    URDF, a re-planned bank), the chunk and the devices; not the seed or the
    run's name and place, which are inputs and outputs."""
    d = to_dict(cfg)
    parts = {k: d[k] for k in ("env", "safety", "action_space", "curriculum", "ppo", "devices", "eval_episodes")}
    files = {v: hashlib.sha256(Path(v).read_bytes()).hexdigest() for v in jax.tree.leaves(d["env"])
             if isinstance(v, str) and os.path.isfile(v)}
    return json.dumps([parts, files, chunk, [str(x) for x in jax.devices()]], sort_keys=True, default=str)


def compile_programs(s: Training) -> None:
    """Builds the trainer and compiles its programs side by side, from the
    state's shapes alone: training here, init and then the final evaluation
    on a worker (on an accelerator the evaluation's compile may run on into
    training, whose host cores are idle). `init_from` is checked first.
    Programs this process compiled for the same settings are used again."""
    cfg = s.cfg
    _enable_cache(cfg.compile_cache)
    key, name = jax.random.PRNGKey(cfg.seed), program_key(cfg, s.chunk)
    s.pool = ThreadPoolExecutor(1)
    kept = _kept.pop(name, None)
    if kept is not None and kept.evaluate is not None and kept.evaluate.cancelled():
        kept = None  # its start stopped before the evaluation compiled (the pool cancels what is queued)
    if kept is None:
        kept = _compile(s, cfg, key, name)
    else:
        s.env, s.space, s.trainer = kept.env, kept.space, kept.trainer
        _check_warm(s, kept.shapes)
        s.times["trace_s"] = s.times["compile_s"] = 0.0
    _kept[name] = kept  # newest last
    while len(_kept) > KEEP_PROGRAMS:
        _kept.pop(next(iter(_kept)))
    s.iterate, s.evaluate_program = kept.iterate, kept.evaluate
    s.state = kept.init(key)


def _check_warm(s: Training, shapes: Any) -> None:
    if s.cfg.init_from and not s.resume:
        s.warm = artifacts.warm_start(shapes, Path(s.cfg.init_from))


def _compile(s: Training, cfg: TrainConfig, key: jax.Array, program: str) -> Programs:
    s.env, s.space, s.trainer = build(cfg)
    t0 = time.perf_counter()
    store = trace_store(cfg, s.chunk, s.env, s.space, program=program)
    lower_init, shapes = trace_init(s.trainer, key, store)
    _check_warm(s, shapes)
    init = s.pool.submit(lambda: lower_init().compile())
    lower = lowerings(s.env, s.trainer, cfg, shapes, s.chunk, store)
    # 0 episodes skips the final evaluation (and its compile)
    evaluate = s.pool.submit(lambda: lower["evaluate"]().compile()) if cfg.eval_episodes > 0 else None
    lowered = lower["iterate"]()
    # tracing and lowering run in Python on every start without a kept
    # trace; XLA's compile is what a persistent-cache hit saves
    s.times["trace_s"] = time.perf_counter() - t0
    iterate = lowered.compile()
    s.times["compile_s"] = time.perf_counter() - t0
    return Programs(s.env, s.space, s.trainer, shapes, init.result(), iterate, evaluate)


def _enable_cache(path: str | None) -> None:
    """The persistent compile cache, where its folder can be made. A run moved
    from another machine names that machine's folder (config.yaml holds the
    resolved path), which may not be writable here; a cache only saves time,
    so one that cannot be used is a warning, not a failed start."""
    try:
        enable_compile_cache(path)
    except OSError as e:
        print(f"warning: compile_cache={path}: {e.strerror or e}; compiling without a cache "
              "(compile_cache=<folder> chooses one)", file=sys.stderr)


def trace_store(cfg: TrainConfig, chunk: int, env: Env, space: ActionSpace,
                folder: str | None | bool = True, program: str | None = None) -> dict | None:
    """How a start's programs are traced: `compile_cache.trace`'s `folder`
    and `key` (`folder=None`: exported, nothing kept; True: the run's
    compile cache where `keep_traces`; `program`: `program_key`'s, where
    already computed), or None where they cannot be exported and are traced by
    `jax.jit` on every start: a backend that calls the host, several devices
    or processes (the exported programs are laid out on one), or a task or
    action space of a user's own code, which the key does not cover."""
    if (env.physics.host_calls or jax.process_count() > 1 or len(parallel.select_devices(cfg.devices)) > 1
            or not all(type(x).__module__.startswith("armjax.") for x in (env, env.physics, space))):
        return None
    if folder is True:
        folder = cfg.compile_cache if cfg.keep_traces else None
    return {"folder": folder, "key": (program or program_key(cfg, chunk)) + _model_key(env)}


def _model_key(env: Env) -> str:
    """The model the env was built from (its MJB bytes: the scene, the arm and
    every file they include) and the self-collision pairs it checks."""
    buffer = np.empty(mujoco.mj_sizeModel(env.model), np.uint8)
    mujoco.mj_saveModel(env.model, None, buffer)
    pairs = getattr(env.self_collision, "pairs", None)
    return hashlib.sha256(buffer.tobytes() + repr(pairs).encode()).hexdigest()


def trace_init(trainer: Trainer, key: jax.Array, store: dict | None) -> tuple[Callable[[], Any], Any]:
    """(a call that lowers `init`, the training state's shapes)."""
    program = _trace(trainer.init, (key,), store, name="init")
    return lambda: program, program.out_shapes()


def lowerings(env: Env, trainer: Trainer, cfg: TrainConfig, shapes: Any, chunk: int,
              store: dict | None) -> dict[str, Callable[[], Any]]:
    """`{"evaluate", "iterate"}`: each program a start compiles besides
    `init`, as a call that traces and lowers it from the state's `shapes`
    (`store`: `trace_store`'s); what it returns has `.compile()`."""
    # the evaluation runs on one device, from host copies of the (replicated) policy
    policy = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), (shapes.params, shapes.obs_stats))
    run = evaluation(env, trainer, cfg.eval_episodes)
    return {"evaluate": lambda: _trace(run, (*policy, _eval_key(cfg)), store, name="evaluate",
                                       compiler_options=evaluation_options()),
            "iterate": lambda: _trace(lambda state: trainer.iterate(state, chunk), (shapes,), store,
                                      name="iterate", donate=True)}


def _trace(fn: Callable[..., Any], args: tuple, store: dict | None, **options: Any) -> Any:
    """`compile_cache.trace` with `store`'s folder and key; `jax.jit` alone where `store` is None."""
    return jitted(fn, args, **options) if store is None else trace(fn, args, **options, **store)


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
        if skipped:  # newer than the restored step: set aside, so that their steps are saved anew
            moved = checkpoint.set_aside(mngr, [step for step, _ in skipped])
            if moved:  # the primary's
                print(f"{s.run_dir / 'checkpoints'}: damaged {', '.join(p.name for p in moved)} kept beside the "
                      f"others; training again from iteration {int(s.state.iteration)}", file=sys.stderr)
        return int(s.state.iteration)
    if s.warm is not None:
        s.state = parallel.place_like(s.state.replace(params=s.warm.params, obs_stats=s.warm.obs_stats), s.state)
    return None


def start(s: Training) -> tuple[Any, int | None]:
    """The run directory, its config and the restored state: (manager, resumed at)."""
    if s.primary:
        artifacts.write_config(s.run_dir, to_dict(s.cfg))
        report = artifacts.write_robot_report(s.run_dir, s.env)
        if report is not None:
            print(f"{report.splitlines()[0]} (report: {s.run_dir / artifacts.ROBOT_REPORT})")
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
    before it: a diverged state is never checkpointed. A stop signal
    (`s.stop`) ends the loop after the chunk in flight.
    """
    guard = Guard(s.trainer.config.steps_per_iteration)
    it = first = int(s.state.iteration)
    t_loop, queue = time.perf_counter(), []  # unlogged chunks: (metrics, first iteration, time seen done)
    s.times["checkpoint_s"] = 0.0
    stop = s.stop or StopRequest()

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

    stopping = False
    try:
        while it < s.total_iters and not (stopping := _stop_agreed(stop)):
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
        if stopping:
            _interrupted(s, mngr, flush, stop.signum or signal.SIGTERM)
    except KeyboardInterrupt:  # a second signal: at once, from wherever it came
        _interrupted(s, mngr, flush, stop.signum or signal.SIGINT)
    s.times["train_s"] = time.perf_counter() - t_loop - s.times["checkpoint_s"]
    return it


def _stop_agreed(stop: "StopRequest") -> bool:
    """Whether to stop before the next chunk. With several processes, once
    any has a stop signal all stop at the same chunk: the next chunk's
    collectives would wait forever for one that left."""
    if jax.process_count() == 1:
        return stop.requested
    return bool(np.asarray(multihost_utils.process_allgather(np.int32(stop.requested))).any())


_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)


def _signal_name(signum: int) -> str:
    return "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name


def _stopped(signum: int) -> str:
    """"interrupted" (Ctrl-C, as the user knows) or "interrupted by SIGTERM"."""
    return "interrupted" if signum == signal.SIGINT else f"interrupted by {_signal_name(signum)}"


class StopRequest:
    """The stop signals of a run: SIGINT (Ctrl-C), SIGTERM (what Slurm,
    Kubernetes, systemd and `docker stop` send before they kill) and SIGUSR1
    (what Slurm's `--signal` sends ahead of a time limit).

    While `training` (the loop, and the final checkpoint's write) the first
    signal ends the run after the chunk in flight, checkpointed, and a
    second raises KeyboardInterrupt at once. Outside it (setup, the final
    evaluation) there is no training to save: a signal raises `Interrupted`
    at once. Handlers are installed only in the main thread, where Python
    delivers signals.

    SIGUSR2 is taken too where a launcher already handles it (submitit, the
    Slurm launcher's, requeues its job on it): the run checkpoints first,
    then the launcher's handler runs, so the requeued job resumes from here."""

    def __init__(self):
        self.requested, self.signum, self.training = False, None, False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            handoff = signal.getsignal(signal.SIGUSR2)
            chained = (signal.SIGUSR2,) if callable(handoff) else ()
            self._previous = {n: signal.signal(n, self._handle) for n in _SIGNALS + chained}
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if not self.training:
            raise Interrupted(signum)
        if self.requested:
            raise KeyboardInterrupt
        self.requested, self.signum = True, signum
        name = _signal_name(signum)
        print(f"\n{'' if signum == signal.SIGINT else name + ': '}stopping after this chunk, with a checkpoint "
              f"({name} again stops at once)", file=sys.stderr)

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        previous, self._previous = self._previous, {}
        for n, handler in previous.items():
            signal.signal(n, handler)
        if isinstance(exc, Interrupted) and exc.signum == signal.SIGUSR2 and callable(previous.get(exc.signum)):
            previous[exc.signum](exc.signum, None)  # the launcher's own handling: submitit requeues, exits


def _interrupted(s: Training, mngr: Any, flush: Callable[[], None], signum: int) -> None:
    """A stop signal: every finished chunk logged, the state checkpointed, one line.

    Rows past the checkpoint (when the interrupt came inside the call that
    held the state) are cut from the log again on resume."""
    flush()
    if not any(isinstance(x, jax.Array) and x.is_deleted() for x in jax.tree.leaves(s.state)):
        it = int(s.state.iteration)
        if it not in mngr.all_steps():
            checkpoint.save(mngr, it, s.state, wait=True)
    checkpoint.wait(mngr)
    raise Interrupted(signum, f"{_stopped(signum)}: the last checkpoint is iteration {mngr.latest_step()} in "
                              f"{s.run_dir}; continue with python train.py resume={s.run_dir}") from None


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
            artifacts.write_json(s.run_dir / "eval.json", result)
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
    after a stop signal (checkpointed), `Diverged` when training went
    non-finite, `rundir.RunDirLocked` when another process holds the run
    directory and `WriteFailed` when the storage refused a write.
    """
    s = None
    with StopRequest() as stop:
        try:
            s = prepare(cfg)
            s.stop = stop
            return _train(s)
        except Interrupted as e:
            if not e.args:  # a signal outside training, raised where it came
                raise Interrupted(e.signum, _stopped_outside_training(s, e.signum)) from None
            raise
        except Exception as e:
            failure = rundir.disk_failure(e)
            if failure is None:
                raise
            message = _write_failed(cfg, s, *failure)
            if os.environ.get("ARMJAX_DEBUG") == "1":
                raise WriteFailed(message) from e
            raise WriteFailed(message) from None
        finally:
            if s is not None and s.lock is not None:
                s.lock.release()


def _train(s: Training) -> dict:
    """`train` once the run directory is locked: compile, start, loop, close, finish."""
    try:
        compile_programs(s)
        mngr, resumed_at = start(s)
    except BaseException:
        _abandon(s)  # a new run that never started leaves nothing behind
        if s.pool is not None:
            s.pool.shutdown(wait=False, cancel_futures=True)
        raise
    s.created = False  # started: the directory stays, whatever follows
    s.times["setup_s"] = time.perf_counter() - s.t_start
    start_iter = int(s.state.iteration)
    s.stop.training, progress = True, None
    try:
        progress = Progress(s, artifacts.MetricsLog(s.run_dir, resumed_at) if s.primary else None, start_iter)
        it = loop(s, mngr, progress)
    except BaseException:
        _close(s, mngr, progress, quiet=True)
        raise
    _close(s, mngr, progress, quiet=False)
    s.stop.training = False
    if s.stop.requested:  # came during the last chunk: trained to the end, not evaluated
        raise Interrupted(s.stop.signum)
    result = finish(s)
    summary = _summary(s, it, start_iter, resumed_at, progress.last, result)
    if s.primary:
        artifacts.write_json(s.run_dir / "summary.json", summary)
    return summary


def _close(s: Training, mngr: Any, progress: Progress | None, quiet: bool) -> None:
    """The logs closed, the last checkpoint's write waited for, the compile
    pool stopped, each whatever the others do. With an error already on its
    way (`quiet`), what fails here is its consequence (a full disk fails
    every write) and is dropped; else the first failure raises."""
    t = time.perf_counter()
    first = None
    for step in (progress.close if progress else None, lambda: checkpoint.wait(mngr), mngr.close,
                 lambda: s.pool.shutdown(wait=False, cancel_futures=True)):
        try:
            if step is not None:
                step()
        except Exception as e:  # noqa: BLE001 - kept, raised below
            first = first or e
    s.times["checkpoint_s"] = s.times.get("checkpoint_s", 0.0) + time.perf_counter() - t
    if first is not None and not quiet:
        raise first


def _stopped_outside_training(s: Training | None, signum: int) -> str:
    if s is not None and "train_s" in s.times:
        return (f"{_stopped(signum)} after training, before its final evaluation: the last checkpoint is "
                f"iteration {checkpoint.steps(s.run_dir / 'checkpoints')[-1]} in {s.run_dir}; evaluate it with "
                f"python -m armjax evaluate {s.run_dir}")
    if s is not None and (s.run_dir / "config.yaml").exists():
        return (f"{_stopped(signum)} before training began: {s.run_dir} is as it was; continue with "
                f"python train.py resume={s.run_dir}")
    return f"{_stopped(signum)} before training began; nothing was written"


def _write_failed(cfg: TrainConfig, s: Training | None, number: int, path: str | None) -> str:
    """One line: the file, why, the newest intact checkpoint, the command that resumes."""
    run_dir = s.run_dir if s is not None else Path(cfg.resume or Path(cfg.runs_dir) / (cfg.run_name or ""))
    why = f"{os.strerror(number)} ({errno.errorcode[number]})"
    removed = checkpoint.remove_partial(run_dir / "checkpoints") if s is not None and s.primary else []
    what = checkpoint.describe_path(path, run_dir) if path else str(run_dir)
    if removed:
        what += f"; its partial files removed"
    fix = rundir.REMEDY.get(number, "once that is fixed")
    if not (run_dir / "config.yaml").exists():
        return f"cannot write {what}: {why}; nothing was written; {fix}, run the same command again"
    newest = checkpoint.newest_intact(run_dir / "checkpoints")
    kept = (f"the newest intact checkpoint is iteration {newest} ({run_dir / 'checkpoints' / str(newest)})"
            if newest is not None else "no checkpoint was complete yet (a resume starts at iteration 0)")
    return f"cannot write {what}: {why}; {kept}; {fix}, continue with python train.py resume={run_dir}"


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
