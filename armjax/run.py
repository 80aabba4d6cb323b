"""The host side of a training run: build from config, loop, log, checkpoint, evaluate.

Everything here sits outside the compiled core. It calls the jitted
`trainer.iterate(state, chunk)` repeatedly and does the I/O between calls:
metrics to JSONL and TensorBoard, a progress bar, Orbax checkpoints, and the
final evaluation. A run directory holds everything needed to resume or
evaluate it:

    runs/<name>/config.yaml  metrics.jsonl  tb/  checkpoints/  eval.json  [video.mp4]
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np
import yaml

from armjax import checkpoint, curriculum, envs, parallel, resolvers, spaces  # noqa: F401 (resolvers: registers them)
from armjax.envs.base import Env
from armjax.evaluate import evaluate, evaluation
from armjax.ppo import PPOConfig, Trainer, TrainState, make_train
from armjax.spaces.base import ActionSpace


class Run(NamedTuple):
    config: dict
    env: Env
    space: ActionSpace
    trainer: Trainer
    state: TrainState | None
    params: Any
    obs_stats: Any
    directory: Path | None


def _plain(cfg: Any) -> dict:
    """A Hydra/OmegaConf config (or a dict) as plain Python containers."""
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            return OmegaConf.to_container(cfg, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    return json.loads(json.dumps(cfg))


CONFIG_DIR = Path(__file__).resolve().parent / "configs"


def compose(overrides: list[str] | None = None) -> dict:
    """The config `python train.py <overrides>` would run, as a plain dict.

    For notebooks and scripts: `train(compose(["env=arm_reach", "seed=1"]))`.
    """
    from hydra import compose as hydra_compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base=None):
        cfg = hydra_compose(config_name="config", overrides=list(overrides or []))
    cfg = _plain(cfg)
    cfg.pop("hydra", None)
    return cfg


def read_metrics(run_dir: Path) -> dict[str, np.ndarray]:
    """A run's metrics.jsonl as columns: {"env_steps": array, "success_rate": array, ...}."""
    rows = [json.loads(line) for line in (Path(run_dir) / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return {k: np.array([r[k] for r in rows]) for k in rows[0]} if rows else {}


def ppo_config(cfg: dict) -> PPOConfig:
    fields = {f.name for f in dataclasses.fields(PPOConfig)}
    opts = dict(cfg["ppo"])
    bad = sorted(set(opts) - fields)
    if bad:
        raise ValueError(f"unknown ppo option(s) {bad}; valid: {', '.join(sorted(fields))}")
    opts["hidden"] = tuple(opts.get("hidden", PPOConfig.hidden))
    opts["total_env_steps"] = int(float(cfg["total_env_steps"]))
    return PPOConfig(**opts)


def build(cfg: Any, devices: int | str | None = None) -> tuple[Env, ActionSpace, Trainer]:
    """Environment, action space and compiled-core trainer described by `cfg`.

    `devices` (default: the config's) picks the devices the trainer runs
    data-parallel on; the state's layout is the same for every count.
    """
    cfg = _plain(cfg)
    env_opts = dict(cfg["env"])
    name = env_opts.pop("name")
    physics = cfg.get("physics", {"backend": "auto"})
    env = envs.make(name, physics=physics["backend"], constraints=physics.get("constraints", False), **env_opts)
    space_cfg = cfg.get("action_space", {"name": "continuous"})
    space = spaces.make(space_cfg["name"], env, **(space_cfg.get("options") or {}))
    cur = curriculum.make_config(cfg.get("curriculum"))
    chosen = parallel.select_devices(cfg.get("devices", 1) if devices is None else devices)
    if len(chosen) == 1:
        return env, space, make_train(env, space, ppo_config(cfg), curriculum=cur)
    return env, space, parallel.make_parallel_train(env, space, ppo_config(cfg), chosen, curriculum=cur)


def enable_compile_cache(path: str | None) -> None:
    if not path:
        return
    path = os.path.expanduser(path)
    Path(path).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


class MetricsLog:
    """metrics.jsonl (one line per PPO iteration) plus TensorBoard scalars."""

    def __init__(self, directory: Path, resume_iteration: int | None = None):
        self.path = directory / "metrics.jsonl"
        if resume_iteration is not None and self.path.exists():
            # lines past the checkpoint were lost with the killed run; drop them
            keep = [
                line
                for line in self.path.read_text().splitlines()
                if line.strip() and json.loads(line)["iteration"] <= resume_iteration
            ]
            self.path.write_text("".join(k + "\n" for k in keep))
        self._file = self.path.open("a")
        try:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(directory / "tb"))
        except ImportError:  # pragma: no cover
            self._tb = None

    def write(self, rows: list[dict]) -> None:
        for row in rows:
            self._file.write(json.dumps(row) + "\n")
            if self._tb is not None:
                for k, v in row.items():
                    if k not in ("iteration", "env_steps"):
                        self._tb.add_scalar(k, v, int(row["env_steps"]))
        self._file.flush()

    def close(self) -> None:
        self._file.close()
        if self._tb is not None:
            self._tb.close()


def _rows(metrics: dict, start_iteration: int, since: float) -> list[dict]:
    """One row per iteration; wall_s is the time from `since` to when they are done."""
    m = {k: np.asarray(v) for k, v in jax.device_get(metrics).items()}
    wall = time.perf_counter() - since
    n = len(m["env_steps"])
    return [
        {"iteration": start_iteration + i + 1, "wall_s": round(wall, 3), **{k: float(v[i]) for k, v in m.items()}}
        for i in range(n)
    ]


def _progress(total: int, initial: int, enabled: bool):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, dynamic_ncols=True,
                desc="train", smoothing=0.3)


def train(cfg: Any) -> dict:
    """Runs (or resumes) a training run; returns its summary."""
    t_start = time.perf_counter()
    # first: resolving the rest of the config already starts JAX's backend
    parallel.initialize_distributed(_plain(cfg.get("distributed") or {}))
    cfg = _plain(cfg)
    # with several processes (hosts) every one runs this function; the
    # first alone writes files other than checkpoints (Orbax coordinates those)
    primary = jax.process_index() == 0
    resume_dir = Path(cfg["resume"]) if cfg.get("resume") else None
    if resume_dir is not None:
        if not (resume_dir / "config.yaml").exists():
            raise FileNotFoundError(f"resume={resume_dir}: no config.yaml there (not a run directory)")
        # the saved config defines the run, so a resumed run is the same run
        cfg = yaml.safe_load((resume_dir / "config.yaml").read_text())
        run_dir = resume_dir
    else:
        if jax.process_count() > 1 and not cfg.get("run_name"):
            raise ValueError("run_name=null with several processes: name the run, so that every process "
                             "writes to the same run directory")
        name = cfg.get("run_name") or f"{cfg['env']['name']}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
        run_dir = Path(cfg["runs_dir"]) / name
        if (run_dir / "checkpoints").exists():
            raise FileExistsError(f"{run_dir} already holds a run; use resume={run_dir} or another run_name")
        cfg["run_name"] = name
        if primary:
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))

    enable_compile_cache(cfg.get("compile_cache"))
    env, space, trainer = build(cfg)
    pc = trainer.config
    chunk = max(1, min(int(cfg["chunk_iterations"]), pc.num_iterations))
    total_iters = math.ceil(pc.num_iterations / chunk) * chunk
    ckpt_every = max(chunk, math.ceil(int(cfg["checkpoint_every"]) / chunk) * chunk)
    episodes = int(cfg["eval_episodes"])  # 0 skips the final evaluation (and its compile)
    eval_key = jax.random.PRNGKey(int(cfg["eval_seed"]))

    # The programs compile side by side, from the state's shapes alone: the
    # training program here, init and then the final evaluation on a worker
    # (on an accelerator the evaluation's compile may run on into training,
    # whose host cores are idle)
    key = jax.random.PRNGKey(int(cfg["seed"]))
    traced_init = jax.jit(trainer.init).trace(key)
    shapes = traced_init.out_info
    pool = ThreadPoolExecutor(1)
    init = pool.submit(lambda: jax.block_until_ready(traced_init.lower().compile()(key)))
    program = None
    # the evaluation runs on one device, from host copies of the (replicated) policy
    policy_shapes = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), (shapes.params, shapes.obs_stats))
    if episodes > 0:
        evaluate_program = jax.jit(evaluation(env, space, trainer, episodes))
        program = pool.submit(lambda: evaluate_program.lower(*policy_shapes, eval_key).compile())
    t0 = time.perf_counter()
    iterate = jax.jit(trainer.iterate, static_argnums=1, donate_argnums=0).lower(shapes, chunk).compile()
    compile_s = time.perf_counter() - t0
    state = init.result()
    mngr = checkpoint.manager(run_dir / "checkpoints")
    resumed_at = None
    if resume_dir is not None and mngr.latest_step() is not None:
        state = parallel.place_like(checkpoint.restore(mngr, state), state)
        resumed_at = int(state.iteration)
    elif cfg.get("init_from"):
        state = parallel.place_like(warm_start(state, Path(cfg["init_from"])), state)
    setup_s = time.perf_counter() - t_start

    log = MetricsLog(run_dir, resumed_at) if primary else None
    start_iter = int(state.iteration)
    bar = _progress(total_iters * pc.steps_per_iteration, start_iter * pc.steps_per_iteration,
                    primary and cfg.get("progress", True))
    checkpoint_s = 0.0
    last: dict = {}
    it = start_iter
    pending = None  # (metrics, first iteration) of the last chunk, not yet logged
    t_loop = t_flush = time.perf_counter()

    def flush() -> None:
        # called once the next chunk is dispatched: fetching waits for this
        # chunk, and writing its rows (tens of ms) no longer stalls the device
        nonlocal pending, last, t_flush
        rows = _rows(*pending, since=t_loop + checkpoint_s)
        pending = None
        if log is not None:
            log.write(rows)
        last = rows[-1]
        if bar is not None:
            t = time.perf_counter()
            bar.update(len(rows) * pc.steps_per_iteration)
            bar.set_postfix(sps=f"{len(rows) * pc.steps_per_iteration / (t - t_flush):,.0f}",
                            ret=f"{last['episode_return']:.2f}", succ=f"{last['success_rate']:.3f}")
            t_flush = t

    try:
        while it < total_iters:
            state, metrics = iterate(state)
            if pending is not None:
                flush()
            pending = (metrics, it)
            it += chunk
            if it % ckpt_every == 0 or it >= total_iters:
                # a checkpoint's rows are on disk before it is, so a resumed
                # metrics.jsonl has every iteration up to the checkpoint
                flush()
                t = time.perf_counter()
                checkpoint.save(mngr, it, state, wait=False)
                checkpoint_s += time.perf_counter() - t
        train_s = time.perf_counter() - t_loop - checkpoint_s
    finally:
        if bar is not None:
            bar.close()
        if log is not None:
            log.close()
        t = time.perf_counter()
        mngr.wait_until_finished()
        checkpoint_s += time.perf_counter() - t
        pool.shutdown(wait=False, cancel_futures=True)

    t = time.perf_counter()
    result = None
    policy = jax.device_get((state.params, state.obs_stats))
    if program is not None:
        result = evaluate(env, space, trainer, *policy, eval_key, episodes, program.result())
        if primary:
            (run_dir / "eval.json").write_text(json.dumps(result, indent=2) + "\n")
    eval_s = time.perf_counter() - t
    if cfg.get("video") and primary:
        from armjax.render import render_policy_video

        run = Run(cfg, env, space, trainer, state, *policy, run_dir)
        render_policy_video(run, run_dir / "video.mp4")

    summary = {
        "run_dir": str(run_dir),
        "env": cfg["env"]["name"],
        "physics": env.physics.name,
        "action_space": space.name,
        "num_envs": pc.num_envs,
        "devices": len(parallel.state_devices(state)),
        "iterations": it,
        "env_steps": int(state.env_steps),
        # setup: config, model, env, network init and the compiles (wall);
        # compile: the training program's, which overlaps the rest of setup
        "setup_s": round(setup_s, 2),
        "compile_s": round(compile_s, 2),
        "train_s": round(train_s, 2),
        "checkpoint_s": round(checkpoint_s, 2),
        "env_steps_per_s": round((it - start_iter) * pc.steps_per_iteration / max(train_s, 1e-9)),
        "eval_s": round(eval_s, 2),
        "total_s": round(time.perf_counter() - t_start, 2),
        "resumed_at_iteration": resumed_at,
        "final_training_success": last.get("success_rate"),
        "eval": result,
    }
    if primary:
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def warm_start(state: TrainState, source: Path) -> TrainState:
    """`state` with the parameters and observation normalizer of run `source`.

    Arrays of equal shape are copied. A source whose observation is a prefix
    of this run's (a reach policy started on the obstacle task, whose first
    28 features are the reach features) is embedded: the first layer's extra
    input rows start at zero, so the warm-started policy first acts exactly
    as the source did, and the normalizer keeps the source's statistics for
    the shared features (unit variance for the new ones). Anything else of a
    different shape is an error naming it.
    """
    if not (source / "checkpoints").exists():
        raise FileNotFoundError(f"init_from={source}: no checkpoints there")
    mngr = checkpoint.manager(source / "checkpoints")
    restored = mngr.restore(mngr.latest_step(), args=checkpoint.ocp.args.StandardRestore())
    from flax import serialization

    def fit(path, want, have):
        want_shape, have = np.shape(want), np.asarray(have)
        if have.shape == want_shape:
            return have.astype(np.asarray(want).dtype)
        # an input layer's kernel (in, out): the source's inputs come first
        if (have.ndim == 2 and len(want_shape) == 2 and have.shape[1] == want_shape[1]
                and have.shape[0] < want_shape[0]):
            out = np.zeros(want_shape, np.asarray(want).dtype)
            out[: have.shape[0]] = have
            return out
        raise ValueError(
            f"init_from={source}: parameter {jax.tree_util.keystr(path)} has shape {have.shape} "
            f"there and {want_shape} here"
        )

    target = serialization.to_state_dict(jax.device_get(state.params))
    source_params = restored["params"]
    flat = jax.tree_util.tree_flatten_with_path(target)[0]
    src = dict(jax.tree_util.tree_flatten_with_path(source_params)[0])
    missing = [jax.tree_util.keystr(p) for p, _ in flat if p not in src]
    if missing:
        raise ValueError(f"init_from={source}: parameters {missing[:3]} missing there (another network?)")
    leaves = [fit(p, x, src[p]) for p, x in flat]
    params = serialization.from_state_dict(
        state.params, jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(target), leaves)
    )

    stats = restored["obs_stats"]
    mean, m2 = np.asarray(stats["mean"]), np.asarray(stats["m2"])
    size = int(np.shape(state.obs_stats.mean)[0])
    count = float(np.asarray(stats["count"]))
    if mean.shape[0] > size:
        raise ValueError(f"init_from={source}: observation size {mean.shape[0]} there, {size} here")
    if mean.shape[0] < size:
        # the new features' statistics are unknown; a capped count lets the
        # running normalizer take them up within a few iterations
        count = min(count, 1e5)
        var = m2 / max(float(np.asarray(stats["count"])), 1.0)
        full_var = np.ones(size, np.float32)
        full_var[: mean.shape[0]] = var
        full_mean = np.zeros(size, np.float32)
        full_mean[: mean.shape[0]] = mean
        mean, m2 = full_mean, full_var * count
    obs_stats = state.obs_stats.replace(
        count=jax.numpy.asarray(count, jax.numpy.float32),
        mean=jax.numpy.asarray(mean, jax.numpy.float32),
        m2=jax.numpy.asarray(m2, jax.numpy.float32),
    )
    return state.replace(params=params, obs_stats=obs_stats)


def load_run(run_dir: Path) -> Run:
    """A finished or running run's environment, policy and latest checkpoint."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").exists():
        raise FileNotFoundError(f"{run_dir} is not a run directory (no config.yaml)")
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    env, space, trainer = build(cfg, devices=1)  # any device count's checkpoints fit one
    template = jax.jit(trainer.init)(jax.random.PRNGKey(int(cfg["seed"])))
    state = checkpoint.restore(checkpoint.manager(run_dir / "checkpoints"), template)
    return Run(cfg, env, space, trainer, state, state.params, state.obs_stats, run_dir)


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
