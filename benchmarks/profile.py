"""Where one `python train.py env=<task>` start spends its time: the whole
command, each program's compile, and each part of a PPO iteration.

    python benchmarks/profile.py --env arm_reach
    python benchmarks/profile.py --env arm_reach --whole cold-warm
    python benchmarks/profile.py --env arm_reach_obstacles --whole none -- physics=chain   # overrides after --

Tables, every figure from this process or its children on one machine:

* **start** (`--whole cold` or `cold-warm`): `python train.py env=<task>
  <overrides>` in a fresh process, first with an empty `compile_cache=`
  folder (cold), then with that folder again (warm): its wall-clock, its own
  summary's setup, compile, tracing, training and evaluation, and the
  training loop's ms per iteration from its metrics.jsonl. These run first,
  before this process touches the accelerator.
* **compile**: the programs a start compiles (`init`, `evaluate`,
  `iterate`), one after another with no persistent cache, tracing and
  lowering (Python, paid on every start) apart from XLA's compile (what the
  cache saves). `train.py` compiles init and evaluate on a worker beside
  iterate, so its setup is less than their sum where cores are free.
* **iteration**: ms per PPO iteration of the compiled `iterate` (chunks of
  `chunk_iterations`, after `--warm-chunks` chunks from init), then each part
  jitted alone on the state those chunks reached: the rollout (physics step,
  the env's JAX around it, the policy's forward, sampling and log-prob), GAE,
  the update (shuffle, forward, backward and optimizer per minibatch and
  epoch), statistics and metrics. "sum of parts" against the compiled
  iteration says how far separately compiled pieces explain the fused program.
* **host**: the loop's work between chunks (metrics rows, divergence guard,
  metrics log, checkpoint) and how long the `iterate` call takes to return.

The parts are copies of the trainer's closures (armjax/ppo/train.py), built
from the same public pieces (network, action space, `vector_step`,
`values_where`, `losses`), so that each compiles and times alone: the same
work, not the same fused program. Figures are medians over `--repeats`.
The JSON goes to benchmarks/results/profile-<task>-<machine>.json, the
markdown tables beside it (`--markdown` moves them).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import gzip
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from armjax import artifacts, checkpoint
from armjax.config import build, compose
from armjax.envs.base import vector_step
from armjax.ppo import losses
from armjax.ppo.networks import ActorCritic
from armjax.ppo.train import DEALS, Transition, episode_summary, values_where
from armjax.runner import Guard, _rows, lowerings, schedule, trace_init, trace_store
from benchmarks.common import RESULTS_DIR, machine, machine_tag, print_table, run_timed, write_results

ROOT = Path(__file__).resolve().parent.parent
SUMMARY_KEYS = ("setup_s", "compile_s", "trace_s", "train_s", "checkpoint_s", "eval_s", "total_s", "env_steps",
                "iterations", "env_steps_per_s")


def median_s(fn: Callable[[], Any], repeats: int) -> float:
    """Median seconds of `fn()` to a ready result, after one untimed call
    (the first call may still load the executable or allocate)."""
    jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


# ---------------------------------------------------------------- the whole command
def loop_ms(metrics_jsonl: Path) -> dict[str, float]:
    """ms per iteration of a run's training loop, from its rows' `wall_s`
    (each chunk's rows carry the time it was seen done): median, first and
    last chunk."""
    rows = [json.loads(line) for line in metrics_jsonl.read_text().splitlines() if line.strip()]
    ends: dict[float, int] = {}  # chunk end time -> its last iteration
    for r in rows:
        ends[r["wall_s"]] = r["iteration"]
    walls, its = [0.0, *ends], [rows[0]["iteration"] - 1, *ends.values()]
    per = [(walls[i + 1] - walls[i]) * 1e3 / max(its[i + 1] - its[i], 1) for i in range(len(walls) - 1)]
    return {"loop_ms_per_iteration": statistics.median(per), "first_chunk_ms_per_iteration": per[0],
            "last_chunk_ms_per_iteration": per[-1]}


def whole_rows(task: str, overrides: list[str], starts: list[str], timeout: float) -> list[dict]:
    """`python train.py env=<task> <overrides>` in fresh processes, cold and then warm."""
    tmp = Path(tempfile.mkdtemp(prefix="armjax-profile-"))
    rows = []
    for start in starts:
        cmd = [sys.executable, "train.py", f"env={task}", *overrides, f"runs_dir={tmp}", f"run_name={start}",
               f"compile_cache={tmp / 'cache'}"]
        wall, _ = run_timed(cmd, timeout, ROOT)
        summary = json.loads((tmp / start / "summary.json").read_text())
        det = (summary.get("eval") or {}).get("deterministic") or {}
        rows.append({"table": "start", "start": start, "wall_s": wall,
                     **{k: summary.get(k) for k in SUMMARY_KEYS},
                     "success": det.get("success_rate"), "collision": det.get("collision_rate"),
                     **loop_ms(tmp / start / "metrics.jsonl"),
                     "command": " ".join(["python train.py", f"env={task}", *overrides,
                                          "compile_cache=<empty folder>" if start == "cold" else "compile_cache=<same>"])})
    return rows


# ---------------------------------------------------------------- compile per program
def compile_rows(cfg, env, space, trainer, chunk: int) -> tuple[list[dict], dict[str, Any], Any]:
    """(rows, compiled programs, the initial state): each program of a start
    traced and lowered, then compiled by XLA, one after another."""
    key = jax.random.PRNGKey(cfg.seed)
    t0 = time.perf_counter()
    store = trace_store(cfg, chunk, env, space, folder=None)  # traced as train.py traces them, nothing kept
    lower_init, shapes = trace_init(trainer, key, store)
    init_trace = time.perf_counter() - t0
    programs = {"init": lower_init, **lowerings(env, trainer, cfg, shapes, chunk, store)}
    if cfg.eval_episodes == 0:
        programs.pop("evaluate")
    rows, compiled = [], {}
    for name, lower in programs.items():
        t0 = time.perf_counter()
        lowered = lower()
        t1 = time.perf_counter()
        compiled[name] = lowered.compile()
        trace = t1 - t0 + (init_trace if name == "init" else 0.0)
        rows.append({"table": "compile", "program": name, "trace_lower_s": trace,
                     "compile_s": time.perf_counter() - t1})
    state = jax.block_until_ready(compiled["init"](key))
    rows.append({"table": "compile", "program": "sum", "trace_lower_s": sum(r["trace_lower_s"] for r in rows),
                 "compile_s": sum(r["compile_s"] for r in rows)})
    return rows, compiled, state


def iterate_chunks(iterate, state, chunk: int, warm_chunks: int, repeats: int) -> tuple[Any, Any, dict]:
    """The compiled iterate run on from `state`: `warm_chunks` chunks, then
    `repeats` timed ones; (state, last metrics, figures)."""
    for _ in range(warm_chunks):
        state, metrics = iterate(state)
    jax.block_until_ready(state)
    total, returned = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, metrics = iterate(state)  # the state is donated: keep only the newest
        returned.append(time.perf_counter() - t0)
        jax.block_until_ready((state, metrics))
        total.append(time.perf_counter() - t0)
    return state, metrics, {"iteration_ms": statistics.median(total) * 1e3 / chunk,
                            "call_returns_ms": statistics.median(returned) * 1e3}


# ---------------------------------------------------------------- the iteration's parts
def rollout_parts(env, space, trainer) -> dict[str, Callable]:
    """The rollout and its parts as functions to jit: `rollout(ts, key)` as
    the trainer's, also giving the env commands it sent, and over T steps the
    env step alone (`vector_step`), the physics alone and the policy alone."""
    c, net = trainer.config, trainer.network
    max_resets = max(1, int(c.num_envs * c.max_reset_fraction))

    def normalize(stats, obs):
        return stats.normalize(obs) if c.normalize_observations else obs

    def policy_step(params, stats, raw_obs, k):
        obs = normalize(stats, raw_obs)
        dist, value = net.apply(params, obs)
        action = space.sample(dist, k)
        return obs, action, space.log_prob(dist, action), value

    def rollout(ts, key):
        def value_of(raw_obs):
            return net.apply(ts.params, normalize(ts.obs_stats, raw_obs), method=ActorCritic.value)

        def step(carry, k):
            s, running = carry
            obs, action, logp, value = policy_step(ts.params, ts.obs_stats, s.obs, k)
            command = trainer.decode(action, s)
            nxt = vector_step(env, s, command, max_resets)
            final_value = (values_where(value_of, nxt.info["final_obs"], nxt.truncation > 0, max_resets)
                           if c.bootstrap_truncation else jnp.zeros_like(value))
            running = running * c.gamma * (1.0 - nxt.done) + nxt.reward
            tr = Transition(obs, action, logp, value, nxt.reward, nxt.done, nxt.truncation, final_value, nxt.metrics)
            return (nxt, running), (tr, running, s.obs, command)

        keys = jax.random.split(key, c.rollout_length)
        return jax.lax.scan(step, (ts.env_state, ts.running_return), keys)

    def env_only(state, commands):
        # what the rollout keeps of each step, so that none of it is dead code
        def step(s, command):
            nxt = vector_step(env, s, command, max_resets)
            return nxt, (nxt.reward, nxt.done, nxt.truncation, nxt.metrics, nxt.info["final_obs"], s.obs)

        return jax.lax.scan(step, state, commands)

    def physics_only(p, dynamics, commands):
        physics_step = jax.vmap(lambda q, v, u, d: env.physics.step(q, v, u, d))
        commanded = jax.vmap(env.commanded)

        def step(carry, command):
            q, v, u = carry
            u = commanded(u, command)
            q, v = physics_step(q, v, u, dynamics)
            return (q, v, u), None

        return jax.lax.scan(step, (p.qpos, p.qvel, p.ctrl), commands)[0]

    def policy_only(ts, raw_obs, key, env_state):
        def step(_, x):
            raw, k = x
            obs, action, logp, value = policy_step(ts.params, ts.obs_stats, raw, k)
            return None, (obs, action, logp, value, trainer.decode(action, env_state))

        return jax.lax.scan(step, None, (raw_obs, jax.random.split(key, raw_obs.shape[0])))[1]

    return {"rollout": rollout, "env": env_only, "physics": physics_only, "policy": policy_only}


def after_rollout_parts(trainer) -> dict[str, Callable]:
    """GAE (with the reward scale and the last value) and the statistics and
    metrics an iteration computes from the rollout, as the trainer does."""
    c, net = trainer.config, trainer.network

    def gae(ts, env_state, traj, returns_seen):
        scale, return_stats = 1.0, ts.return_stats
        if c.reward_scaling:
            return_stats = return_stats.update(returns_seen[..., None])
            scale = 1.0 / return_stats.std[0]
        obs = ts.obs_stats.normalize(env_state.obs) if c.normalize_observations else env_state.obs
        last_value = net.apply(ts.params, obs, method=ActorCritic.value)
        adv, ret = losses.gae(traj.reward * scale, traj.value, traj.done, traj.truncation, traj.final_value,
                              last_value, c.gamma, c.gae_lambda)
        return adv, ret, return_stats

    def stats(ts, traj, raw_obs, returns):
        obs_stats = ts.obs_stats.update(raw_obs) if c.normalize_observations else ts.obs_stats
        explained = 1.0 - jnp.var(returns - traj.value) / (jnp.var(returns) + 1e-8)
        nonfinite = sum((~jnp.isfinite(p)).sum() for p in jax.tree.leaves(ts.params))
        return obs_stats, episode_summary(traj.metrics), explained, nonfinite

    return {"gae": gae, "stats": stats}


def other_shuffle(name: str) -> str:
    """The `ppo.shuffle` that is not `name`: the profile times it beside."""
    return next(other for other in DEALS if other != name)


def update_parts(trainer, space) -> dict[str, Callable]:
    """The update as the trainer's (epochs of dealing the rollout into
    minibatches and a scan over them), and its parts: one epoch's minibatches
    through the loss alone, with its gradient, and with the optimizer step
    too; `ppo.shuffle`'s deal alone, and the other shuffle's as the alternative."""
    c, net = trainer.config, trainer.network
    steps = c.num_epochs * c.num_minibatches
    lr = optax.linear_schedule(c.learning_rate, 0.0, c.num_iterations * steps) if c.anneal_lr else c.learning_rate
    optimizer = optax.chain(optax.clip_by_global_norm(c.max_grad_norm), optax.adam(lr, eps=1e-5))
    deal, other = DEALS[c.shuffle], DEALS[other_shuffle(c.shuffle)]

    def lean(batch):  # what the loss reads
        return (batch[0]._replace(metrics={}), *batch[1:])

    def loss_fn(params, mb, adv, ret):
        dist, values = net.apply(params, mb.obs)
        terms = losses.ppo_loss_terms(
            space.log_prob(dist, mb.action), mb.logp, adv, values, mb.value, ret, space.entropy(dist),
            clip_eps=c.clip_eps, value_clip_eps=c.value_clip_eps, normalize_advantages=c.normalize_advantages,
            per_head=c.ratio == "per_head")
        return terms["policy_loss"] + c.value_coef * terms["value_loss"] - c.entropy_coef * terms["entropy"], terms

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def minibatch(carry, mb):
        params, opt_state = carry
        (_, terms), grads = grad_fn(params, *mb)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), {**terms, "grad_norm": optax.tree.norm(grads)}

    def update(params, opt_state, batch, keys):
        def epoch(carry, k):
            return jax.lax.scan(minibatch, carry, deal(batch, k, c.num_minibatches))

        return jax.lax.scan(epoch, (params, opt_state), keys)

    def forward(params, mbs):
        return jax.lax.scan(lambda _, mb: (None, loss_fn(params, *mb)[0]), None, mbs)[1]

    def forward_backward(params, mbs):
        def step(total, mb):
            grads = grad_fn(params, *mb)[1]
            return jax.tree.map(jnp.add, total, grads), None

        return jax.lax.scan(step, jax.tree.map(jnp.zeros_like, params), mbs)[0]

    return {"update": update, "forward": forward, "forward_backward": forward_backward,
            "epoch_steps": lambda params, opt_state, mbs: jax.lax.scan(minibatch, (params, opt_state), mbs),
            "deal": lambda batch, keys: jax.lax.map(lambda k: deal(lean(batch), k, c.num_minibatches), keys),
            "alternative": lambda batch, keys: jax.lax.map(lambda k: other(lean(batch), k, c.num_minibatches), keys)}


def time_part(fn: Callable, args: tuple, repeats: int) -> tuple[float, float, Any]:
    """(median ms of the compiled `fn(*args)`, its trace+compile seconds, its output)."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    return median_s(lambda: compiled(*args), repeats) * 1e3, compile_s, compiled(*args)


def time_parts(env, space, trainer, ts, repeats: int) -> tuple[dict[str, float], dict[str, float]]:
    """({part: median ms}, {part: trace+compile s}) of every part, each fed
    what the one before it gave, from training state `ts`."""
    c = trainer.config
    ro, after, up = rollout_parts(env, space, trainer), after_rollout_parts(trainer), update_parts(trainer, space)
    key, ms, compile_s = jax.random.PRNGKey(1), {}, {}

    def run(name, fn, *args):
        ms[name], compile_s[name], out = time_part(fn, args, repeats)
        return out

    (env_state, _), (traj, returns_seen, raw_obs, commands) = run("rollout", ro["rollout"], ts, key)
    run("env", ro["env"], ts.env_state, commands)
    run("physics", ro["physics"], ts.env_state.physics, ts.env_state.info.get("dynamics"), commands)
    run("policy", ro["policy"], ts, raw_obs, key, ts.env_state)
    adv, ret, _ = run("gae", after["gae"], ts, env_state, traj, returns_seen)
    run("stats", after["stats"], ts, traj, raw_obs, ret)
    keys = jax.random.split(key, c.num_epochs)
    run("update", up["update"], ts.params, ts.opt_state, (traj, adv, ret), keys)
    run("deal", up["deal"], (traj, adv, ret), keys)
    if c.num_envs % c.num_minibatches == 0:  # strata deals envs evenly
        run("alternative", up["alternative"], (traj, adv, ret), keys)
    else:
        ms["alternative"], compile_s["alternative"] = float("nan"), None
    lean = (traj._replace(metrics={}), adv, ret)  # what the loss reads
    mbs = jax.tree.map(lambda x: x.reshape((c.num_minibatches, -1) + x.shape[2:]), lean)
    run("forward", up["forward"], ts.params, mbs)
    run("forward_backward", up["forward_backward"], ts.params, mbs)
    run("epoch_steps", up["epoch_steps"], ts.params, ts.opt_state, mbs)
    return ms, compile_s


def iteration_rows(trainer, physics: str, ms: dict, compile_s: dict, iteration_ms: float) -> list[dict]:
    """The iteration table: each part's ms per iteration and share of the
    compiled iteration; differences of two timed parts where a part is not
    timed alone; ms per call (per env step or per minibatch)."""
    c = trainer.config
    e, m, t = c.num_epochs, c.num_minibatches, c.rollout_length
    steps = ms["epoch_steps"] - ms["forward_backward"]
    parts = [  # (name, ms per iteration, calls per iteration, the timed part it is, if one)
        ("iteration (compiled iterate)", iteration_ms, 1, None),
        ("rollout", ms["rollout"], t, "rollout"),
        ("  env step (vector_step)", ms["env"], t, "env"),
        (f"    physics step ({physics})", ms["physics"], t, "physics"),
        ("    env JAX around the physics", ms["env"] - ms["physics"], t, None),
        ("  policy: forward, sample, log-prob", ms["policy"], t, "policy"),
        ("  rest: bootstrap values, stacking", ms["rollout"] - ms["env"] - ms["policy"], t, None),
        ("GAE (with the last value)", ms["gae"], 1, "gae"),
        (f"update ({e} epochs x {m} minibatches)", ms["update"], e * m, "update"),
        (f"  deal into minibatches: shuffle={c.shuffle} ({e}x)", ms["deal"], e, "deal"),
        (f"  forward: loss ({e * m}x)", e * ms["forward"], e * m, "forward"),
        (f"  backward ({e * m}x)", e * (ms["forward_backward"] - ms["forward"]), e * m, None),
        (f"  optimizer: clip, Adam, apply ({e * m}x)", e * steps, e * m, None),
        ("  rest of the update", ms["update"] - ms["deal"] - e * ms["epoch_steps"], 1, None),
        ("statistics and metrics", ms["stats"], 1, "stats"),
    ]
    total = ms["rollout"] + ms["gae"] + ms["update"] + ms["stats"]
    parts.append(("sum of parts (rollout + GAE + update + statistics)", total, 1, None))
    parts.append((f"alternative: shuffle={other_shuffle(c.shuffle)}'s deal ({e}x)", ms["alternative"], e,
                  "alternative"))
    return [{"table": "iteration", "part": name, "ms_per_iteration": v, "share": v / iteration_ms,
             "ms_per_call": v / calls, "compile_s": compile_s.get(timed)} for name, v, calls, timed in parts]


def host_rows(trainer, state, metrics, chunk: int, ckpt_every: int, repeats: int) -> list[dict]:
    """What the training loop does on the host per chunk: the chunk's rows
    (fetched), the divergence guard and the metrics log; and a checkpoint,
    every `ckpt_every` iterations (the call, then until it is written)."""
    guard = Guard(trainer.config.steps_per_iteration)
    with tempfile.TemporaryDirectory() as d:
        log = artifacts.MetricsLog(Path(d))

        def rows_guard_log() -> float:
            fresh = jax.block_until_ready(jax.tree.map(jnp.copy, metrics))  # a fetched array stays fetched
            t0 = time.perf_counter()
            rows = _rows(fresh, 0, 0.0)
            guard.check(rows)
            log.write(rows)
            return time.perf_counter() - t0

        logged = statistics.median(rows_guard_log() for _ in range(repeats))
        log.close()
        mngr = checkpoint.manager(Path(d) / "checkpoints")
        call, written = [], []
        for step in range(1, min(repeats, 3) + 1):
            t0 = time.perf_counter()
            checkpoint.save(mngr, step, state, wait=False)
            call.append(time.perf_counter() - t0)
            checkpoint.wait(mngr)
            written.append(time.perf_counter() - t0)
        mngr.close()
    per_chunk = {"rows, guard and metrics log": logged,
                 "checkpoint call (on the loop's thread)": statistics.median(call) * chunk / ckpt_every,
                 "checkpoint until written": statistics.median(written) * chunk / ckpt_every}
    return [{"table": "host", "part": k, "ms_per_chunk": v * 1e3, "ms_per_iteration": v * 1e3 / chunk}
            for k, v in per_chunk.items()]


# ---------------------------------------------------------------- the device's own timeline
def trace_chunk(iterate, state, chunk: int, out: Path) -> tuple[Any, list[dict]]:
    """One chunk of the compiled iterate under JAX's profiler, its perfetto
    trace saved to `out`; (state, a row per line of each device's timeline)."""
    with tempfile.TemporaryDirectory() as d:
        jax.profiler.start_trace(d, create_perfetto_trace=True)
        t0 = time.perf_counter()
        state, metrics = iterate(state)
        jax.block_until_ready((state, metrics))
        wall = time.perf_counter() - t0
        jax.profiler.stop_trace()
        found = sorted(Path(d).rglob("perfetto_trace.json.gz")) or sorted(Path(d).rglob("*.trace.json.gz"))
        shutil.copy(found[0], out)
    doc = json.loads(gzip.open(out).read())
    return state, device_lines(doc["traceEvents"] if isinstance(doc, dict) else doc, chunk, wall)


def busy_us(spans: list[tuple[float, float]]) -> float:
    """Microseconds covered by the union of (start, duration) spans."""
    total, end = 0.0, -float("inf")
    for start, dur in sorted(spans):
        if start + dur > end:
            total += start + dur - max(start, end)
            end = start + dur
    return total


def device_lines(events: list[dict], chunk: int, wall_s: float) -> list[dict]:
    """Per line of each device (not host) process: events, busy ms (their
    union) and copies per iteration, busy share of the traced wall-clock,
    and the ten names that took longest."""
    meta = [e for e in events if e.get("ph") == "M"]
    procs = {e["pid"]: e["args"].get("name", "") for e in meta if e.get("name") == "process_name"}
    threads = {(e["pid"], e.get("tid")): e["args"].get("name", "") for e in meta if e.get("name") == "thread_name"}
    lines = collections.defaultdict(list)
    for e in events:
        proc = procs.get(e.get("pid"), "")
        if e.get("ph") == "X" and proc and not proc.startswith("/host"):
            lines[(proc, threads.get((e["pid"], e.get("tid")), str(e.get("tid"))))].append(e)
    rows = []
    for (proc, thread), evs in sorted(lines.items()):
        by_name = collections.Counter()
        for e in evs:
            by_name[e.get("name", "")] += e.get("dur", 0.0)
        busy = busy_us([(e["ts"], e.get("dur", 0.0)) for e in evs])
        rows.append({"table": "device", "line": f"{proc} {thread}", "events_per_iteration": len(evs) / chunk,
                     "copies_per_iteration": sum("memcpy" in e.get("name", "").lower() for e in evs) / chunk,
                     "busy_ms_per_iteration": busy / 1e3 / chunk, "busy_share": busy / 1e6 / wall_s,
                     "traced_ms_per_iteration": wall_s * 1e3 / chunk,
                     "top": [[n, round(us / 1e3 / chunk, 4)] for n, us in by_name.most_common(10)]})
    return rows


# ---------------------------------------------------------------- output
def machine_name(m: dict) -> str:
    """The machine in words, as every table names it."""
    host = (f"{m['cores']}-core {m['cpu']} (family {m['cpu_family']}, model {m['cpu_model_number']}, "
            f"{m['vector_isa']})")
    if m["jax_backend"] == "cpu":
        return host
    count = f"{m['device_count']} x " if m["device_count"] > 1 else ""
    return f"{count}{m['device']} ({m['jax_backend']}), host {host}"


def md_table(rows: list[dict], columns: list[str]) -> list[str]:
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:,.2f}" if abs(v) < 100 else f"{v:,.0f}"
        return "–" if v is None else str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    return lines + ["| " + " | ".join(cell(r.get(k)) for k in columns) + " |" for r in rows]


def markdown(task: str, command: str, doc_rows: list[dict], m: dict, date: str, ppo: dict) -> str:
    def table(name):
        return [r for r in doc_rows if r["table"] == name]

    iteration = [{**r, "share": f"{r['share']:.1%}"} for r in table("iteration")]
    lines = [f"### {task}: {machine_name(m)}", "", f"{date}. `{command}`; {ppo['num_envs']} envs x "
             f"{ppo['rollout_length']} steps, {ppo['num_epochs']} epochs x {ppo['num_minibatches']} minibatches, "
             f"hidden {list(ppo['hidden'])}.", ""]
    if table("start"):
        lines += ["Whole command, fresh processes:", ""] + md_table(table("start"), [
            "start", "wall_s", "setup_s", "compile_s", "trace_s", "train_s", "eval_s", "iterations",
            "loop_ms_per_iteration", "first_chunk_ms_per_iteration", "last_chunk_ms_per_iteration", "success",
            "collision"]) + [""]
    lines += ["Compile per program (one after another, no cache):", ""]
    lines += md_table(table("compile"), ["program", "trace_lower_s", "compile_s"]) + [""]
    lines += ["Per iteration (each part compiled alone, medians):", ""]
    lines += md_table(iteration, ["part", "ms_per_iteration", "share", "ms_per_call", "compile_s"]) + [""]
    lines += ["Host work between chunks:", ""]
    lines += md_table(table("host"), ["part", "ms_per_chunk", "ms_per_iteration"]) + [""]
    if table("device"):
        lines += ["The device's timeline over one traced chunk of `iterate` (JAX profiler; per iteration):", ""]
        device = [{**r, "busy_share": f"{r['busy_share']:.1%}"} for r in table("device")]
        lines += md_table(device, ["line", "events_per_iteration", "copies_per_iteration", "busy_ms_per_iteration",
                                   "busy_share", "traced_ms_per_iteration"]) + [""]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="arm_reach")
    p.add_argument("--whole", default="cold", choices=["none", "cold", "cold-warm"],
                   help="time the whole train.py command first: cold, or cold then warm")
    p.add_argument("--warm-chunks", type=int, default=2, help="chunks trained from init before timing")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--timeout", type=float, default=3600, help="seconds for each whole command")
    p.add_argument("--tag", default=None, help="suffix of the results files (default: machine)")
    p.add_argument("--markdown", default=None, help="where the markdown tables go (default: beside the JSON)")
    p.add_argument("--trace", default=None, help="also trace one chunk with JAX's profiler; its perfetto trace here")
    p.add_argument("overrides", nargs="*", help="train.py overrides (after --)")
    args = p.parse_args()
    starts = {"none": [], "cold": ["cold"], "cold-warm": ["cold", "warm"]}[args.whole]
    # fresh processes first: this one would otherwise hold the accelerator's memory
    rows = whole_rows(args.env, args.overrides, starts, args.timeout)
    t0 = time.perf_counter()
    cfg = compose([f"env={args.env}", *args.overrides])
    env, space, trainer = build(cfg)
    build_row = {"table": "compile", "program": "compose and build (Python)", "trace_lower_s": time.perf_counter() - t0}
    chunk, _, ckpt_every = schedule(cfg)
    compiles, programs, state = compile_rows(cfg, env, space, trainer, chunk)
    state, metrics, it = iterate_chunks(programs["iterate"], state, chunk, args.warm_chunks, args.repeats)
    device = []
    if args.trace:
        state, device = trace_chunk(programs["iterate"], state, chunk, Path(args.trace))
    ms, compile_s = time_parts(env, space, trainer, state, args.repeats)
    rows += [build_row, *compiles, *iteration_rows(trainer, env.physics.name, ms, compile_s, it["iteration_ms"])]
    rows += host_rows(trainer, state, metrics, chunk, ckpt_every, args.repeats)
    rows.append({"table": "host", "part": "iterate call returns after", "ms_per_chunk": it["call_returns_ms"],
                 "ms_per_iteration": it["call_returns_ms"] / chunk})
    rows += device
    for name in ("start", "compile", "iteration", "host", "device"):
        print_table([{k: v for k, v in r.items() if k not in ("table", "command", "top")}
                     for r in rows if r["table"] == name])
    tag = f"{args.env}-{args.tag or machine_tag()}"
    ppo = dataclasses.asdict(trainer.config)
    command = "python benchmarks/profile.py " + " ".join(sys.argv[1:])
    config = {**vars(args), "command": command, "chunk_iterations": chunk, "checkpoint_every": ckpt_every,
              "physics": env.physics.name, "ppo": ppo}
    path = write_results("profile", rows, config, tag=tag)
    doc = json.loads(path.read_text())
    md = markdown(args.env, command, rows, doc["machine"], doc["date"], ppo)
    out = Path(args.markdown) if args.markdown else path.with_suffix(".md")
    out.write_text(md + "\n")
    print(md)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
