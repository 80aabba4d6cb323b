"""The host loop of a training run: prepare, compile, loop, finish.

Everything here sits outside the compiled core. It calls the jitted
`trainer.iterate(state, chunk)` repeatedly and does the I/O between calls:
metrics to JSONL and TensorBoard, a progress bar, Orbax checkpoints, and the
final evaluation, into a run directory (`armjax.artifacts`).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import os
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

from armjax import artifacts, checkpoint, parallel
from armjax.config import build, plain
from armjax.envs.base import Env
from armjax.evaluate import evaluate, evaluation
from armjax.render import render_policy_video
from armjax.ppo import Trainer, TrainState
from armjax.spaces.base import ActionSpace


def enable_compile_cache(path: str | None) -> None:
    if not path:
        return
    path = os.path.expanduser(path)
    Path(path).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@dataclasses.dataclass
class Session:
    """A run being trained: what `prepare` and `compile` set up for `loop`."""

    cfg: dict
    run_dir: Path
    resume: bool
    primary: bool  # the process that writes files other than checkpoints
    t_start: float
    env: Env | None = None
    space: ActionSpace | None = None
    trainer: Trainer | None = None
    chunk: int = 1
    total_iters: int = 1
    ckpt_every: int = 1
    state: TrainState | None = None
    iterate: Callable | None = None
    evaluate_program: Future | None = None
    pool: ThreadPoolExecutor | None = None
    times: dict[str, float] = dataclasses.field(default_factory=dict)


def prepare(cfg: Any) -> Session:
    """The run directory and its config: a new run's, or the saved one of `resume=`."""
    t_start = time.perf_counter()
    # first: resolving the rest of the config already starts JAX's backend
    parallel.initialize_distributed(plain(cfg.get("distributed") or {}))
    cfg = plain(cfg)
    # with several processes (hosts) every one runs this function; the
    # first alone writes files other than checkpoints (Orbax coordinates those)
    primary = jax.process_index() == 0
    if cfg.get("resume"):
        run_dir = Path(cfg["resume"])
        if not (run_dir / "config.yaml").exists():
            raise FileNotFoundError(f"resume={run_dir}: no config.yaml there (not a run directory)")
        # the saved config defines the run, so a resumed run is the same run
        return Session(artifacts.read_config(run_dir), run_dir, True, primary, t_start)
    if jax.process_count() > 1 and not cfg.get("run_name"):
        raise ValueError("run_name=null with several processes: name the run, so that every process "
                         "writes to the same run directory")
    name = cfg.get("run_name") or f"{cfg['env']['name']}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    run_dir = Path(cfg["runs_dir"]) / name
    if (run_dir / "checkpoints").exists():
        raise FileExistsError(f"{run_dir} already holds a run; use resume={run_dir} or another run_name")
    cfg["run_name"] = name
    if primary:
        artifacts.write_config(run_dir, cfg)
    return Session(cfg, run_dir, False, primary, t_start)


def compile_programs(s: Session) -> None:
    """Builds the trainer and compiles its programs side by side, from the
    state's shapes alone: training here, init and then the final evaluation
    on a worker (on an accelerator the evaluation's compile may run on into
    training, whose host cores are idle)."""
    cfg = s.cfg
    enable_compile_cache(cfg.get("compile_cache"))
    s.env, s.space, s.trainer = build(cfg)
    pc = s.trainer.config
    s.chunk = max(1, min(int(cfg["chunk_iterations"]), pc.num_iterations))
    s.total_iters = math.ceil(pc.num_iterations / s.chunk) * s.chunk
    s.ckpt_every = max(s.chunk, math.ceil(int(cfg["checkpoint_every"]) / s.chunk) * s.chunk)
    key = jax.random.PRNGKey(int(cfg["seed"]))
    traced_init = jax.jit(s.trainer.init).trace(key)
    shapes = traced_init.out_info
    pool = ThreadPoolExecutor(1)
    init = pool.submit(lambda: jax.block_until_ready(traced_init.lower().compile()(key)))
    episodes = int(cfg["eval_episodes"])  # 0 skips the final evaluation (and its compile)
    if episodes > 0:
        # the evaluation runs on one device, from host copies of the (replicated) policy
        policy = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), (shapes.params, shapes.obs_stats))
        program = jax.jit(evaluation(s.env, s.trainer, episodes))
        s.evaluate_program = pool.submit(lambda: program.lower(*policy, _eval_key(cfg)).compile())
    t0 = time.perf_counter()
    s.iterate = jax.jit(s.trainer.iterate, static_argnums=1, donate_argnums=0).lower(shapes, s.chunk).compile()
    s.times["compile_s"] = time.perf_counter() - t0
    s.state = init.result()
    s.pool = pool


def _eval_key(cfg: dict) -> jax.Array:
    return jax.random.PRNGKey(int(cfg["eval_seed"]))


def restore(s: Session, mngr: Any) -> int | None:
    """The state from the run's newest checkpoint (resume) or another run's
    policy (`init_from`); the iteration resumed at, if any."""
    if s.resume and mngr.latest_step() is not None:
        s.state = parallel.place_like(checkpoint.restore(mngr, s.state), s.state)
        return int(s.state.iteration)
    if s.cfg.get("init_from"):
        s.state = parallel.place_like(artifacts.warm_start(s.state, Path(s.cfg["init_from"])), s.state)
    return None


def _rows(metrics: dict, start_iteration: int, since: float) -> list[dict]:
    """One row per iteration; wall_s is the time from `since` to when they are done."""
    m = {k: np.asarray(v) for k, v in jax.device_get(metrics).items()}
    wall = time.perf_counter() - since
    return [{"iteration": start_iteration + i + 1, "wall_s": round(wall, 3), **{k: float(v[i]) for k, v in m.items()}}
            for i in range(len(m["env_steps"]))]


class Progress:
    """The progress bar (tqdm) and the metrics log, fed one chunk's rows at a time."""

    def __init__(self, s: Session, log: artifacts.MetricsLog | None, start_iter: int):
        self.log, self.last, self.t_flush = log, {}, time.perf_counter()
        self.steps = s.trainer.config.steps_per_iteration
        self.bar = None
        if s.primary and s.cfg.get("progress", True):
            from tqdm.auto import tqdm

            self.bar = tqdm(total=s.total_iters * self.steps, initial=start_iter * self.steps, unit="step",
                            unit_scale=True, dynamic_ncols=True, desc="train", smoothing=0.3)

    def write(self, rows: list[dict]) -> None:
        if self.log is not None:
            self.log.write(rows)
        self.last = rows[-1]
        if self.bar is not None:
            t = time.perf_counter()
            self.bar.update(len(rows) * self.steps)
            self.bar.set_postfix(sps=f"{len(rows) * self.steps / (t - self.t_flush):,.0f}",
                                 ret=f"{self.last['episode_return']:.2f}", succ=f"{self.last['success_rate']:.3f}")
            self.t_flush = t

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.log is not None:
            self.log.close()


def loop(s: Session, mngr: Any, progress: Progress) -> int:
    """Trains to the end in chunks, checkpointing every `ckpt_every` iterations; the last iteration."""
    it = int(s.state.iteration)
    pending = None  # (metrics, first iteration) of the last chunk, not yet logged
    t_loop, checkpoint_s = time.perf_counter(), 0.0

    def flush() -> None:
        # called once the next chunk is dispatched: fetching waits for this
        # chunk, and writing its rows (tens of ms) no longer stalls the device
        nonlocal pending
        progress.write(_rows(*pending, since=t_loop + checkpoint_s))
        pending = None

    while it < s.total_iters:
        s.state, metrics = s.iterate(s.state)
        if pending is not None:
            flush()
        pending = (metrics, it)
        it += s.chunk
        if it % s.ckpt_every == 0 or it >= s.total_iters:
            # a checkpoint's rows are on disk before it is, so a resumed
            # metrics.jsonl has every iteration up to the checkpoint
            flush()
            t = time.perf_counter()
            checkpoint.save(mngr, it, s.state, wait=False)
            checkpoint_s += time.perf_counter() - t
    s.times["train_s"] = time.perf_counter() - t_loop - checkpoint_s
    s.times["checkpoint_s"] = checkpoint_s
    return it


def finish(s: Session) -> dict | None:
    """The final evaluation (eval.json) and video of the trained policy."""
    t = time.perf_counter()
    result = None
    policy = jax.device_get((s.state.params, s.state.obs_stats))
    if s.evaluate_program is not None:
        result = evaluate(s.env, s.trainer, *policy, _eval_key(s.cfg), int(s.cfg["eval_episodes"]),
                          s.evaluate_program.result())
        if s.primary:
            (s.run_dir / "eval.json").write_text(json.dumps(result, indent=2) + "\n")
    s.times["eval_s"] = time.perf_counter() - t
    if s.cfg.get("video") and s.primary:
        run = artifacts.Run(s.cfg, s.env, s.space, s.trainer, s.state, *policy, s.run_dir)
        render_policy_video(run, s.run_dir / "video.mp4")
    return result


def train(cfg: Any) -> dict:
    """Runs (or resumes) a training run; returns its summary."""
    s = prepare(cfg)
    compile_programs(s)
    mngr = checkpoint.manager(s.run_dir / "checkpoints")
    resumed_at = restore(s, mngr)
    s.times["setup_s"] = time.perf_counter() - s.t_start
    start_iter = int(s.state.iteration)
    log = artifacts.MetricsLog(s.run_dir, resumed_at) if s.primary else None
    progress = Progress(s, log, start_iter)
    try:
        it = loop(s, mngr, progress)
    finally:
        progress.close()
        t = time.perf_counter()
        mngr.wait_until_finished()
        s.times["checkpoint_s"] = s.times.get("checkpoint_s", 0.0) + time.perf_counter() - t
        s.pool.shutdown(wait=False, cancel_futures=True)
    result = finish(s)
    summary = _summary(s, it, start_iter, resumed_at, progress.last, result)
    if s.primary:
        (s.run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _summary(s: Session, it: int, start_iter: int, resumed_at: int | None, last: dict, result: dict | None) -> dict:
    pc, t = s.trainer.config, s.times
    return {
        "run_dir": str(s.run_dir),
        "env": s.cfg["env"]["name"],
        "physics": s.env.physics.name,
        "action_space": s.space.name,
        "num_envs": pc.num_envs,
        "devices": len(parallel.state_devices(s.state)),
        "iterations": it,
        "env_steps": int(s.state.env_steps),
        # setup: config, model, env, network init and the compiles (wall);
        # compile: the training program's, which overlaps the rest of setup
        **{k: round(t[k], 2) for k in ("setup_s", "compile_s", "train_s", "checkpoint_s")},
        "env_steps_per_s": round((it - start_iter) * pc.steps_per_iteration / max(t["train_s"], 1e-9)),
        "eval_s": round(t["eval_s"], 2),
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
        f"time          setup {s['setup_s']:.1f} s (compile {s['compile_s']:.1f} s)   train {s['train_s']:.1f} s   "
        f"checkpoints {s['checkpoint_s']:.1f} s   eval {s['eval_s']:.1f} s   (total {s['total_s']:.1f} s)",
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
