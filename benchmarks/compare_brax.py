"""armjax PPO vs Brax PPO (`brax.training.agents.ppo.train`) on arm_reach, back to back.

    python benchmarks/compare_brax.py                       # CPU: 32 envs, small budget
    python benchmarks/compare_brax.py --envs 4096 16384     # on a GPU: both on MJX

Same task, same machine, one process. Physics: on the CPU armjax uses its
`mujoco` backend (MuJoCo C batch) and Brax its only option, MJX, through
`armjax.adapters.brax.BraxReach`; on an accelerator both use MJX. On the CPU
armjax also runs its own CPU recipe (1024 envs) as a reference row.

Hyperparameters, matched: num_envs; unroll_length = rollout_length = 16;
num_minibatches = 8 with batch_size = num_envs / 8, so one Brax training step
is one armjax iteration (num_envs × 16 samples); num_updates_per_batch =
num_epochs = 4; lr 1e-3; entropy 0; γ 0.99; GAE λ 0.95; clip 0.2; value coef
0.5; max grad-norm 0.5; observation normalization; advantage normalization;
no reward scaling; policy and value MLPs 64-64 tanh, Gaussian policy with a
state-independent log σ (init σ = 1), actions clipped by the env; episode
length 100. What still differs (trainer design, not settings):

* time limits: armjax bootstraps truncated episodes from V(final_obs); Brax
  masks truncated steps out of GAE (its default; its `bootstrap_on_timeout`
  uses the current state's value instead);
* resets: armjax draws a fresh episode at every end; Brax's AutoResetWrapper
  restores each env slot's first state (same start and target);
* minibatches: Brax shuffles whole 16-step trajectories, armjax single steps;
* init: Brax lecun-uniform kernels, armjax orthogonal; Brax's Welford
  observation stats are updated before the epochs, armjax's after;
* success: armjax's figure is successes / episodes ended in the iteration;
  Brax's is its training-metrics logger's mean over the last 100 episodes
  (`log_training_metrics`), logged every training step.

Brax 0.14.2 calls `jax.device_put_replicated`, which this JAX no longer has;
`_install_device_put_replicated_shim` below puts an equivalent in place for
this script only (the library itself does not touch jax).
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

# runnable as a script from the repo root as well as with -m
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import print_table, write_results  # noqa: E402
from benchmarks.trainers import MIN_EPISODES, TARGET, Run, load_average, run_armjax  # noqa: E402

CPU_RECIPE_ENVS = 1024
SHARED = dict(rollout_length=16, num_epochs=4, learning_rate=1e-3)


def _install_device_put_replicated_shim() -> bool:
    """`jax.device_put_replicated(x, devices)`: x stacked once per device along
    a new leading axis, that axis sharded over the devices (what pmap takes)."""
    if hasattr(jax, "device_put_replicated"):
        return False

    def device_put_replicated(x: Any, devices: list) -> Any:
        mesh = jax.sharding.Mesh(np.array(devices), ("d",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("d"))

        def put(a):
            a = jnp.asarray(a)
            return jax.device_put(jnp.broadcast_to(a, (len(devices),) + a.shape), sharding)

        return jax.tree.map(put, x)

    jax.device_put_replicated = device_put_replicated
    return True


class _Stop(Exception):
    """Raised from Brax's host-side progress callback to end training early."""


def _brax_networks():
    """The armjax trunks in Brax's terms: 64-64 tanh, a state-independent log σ from 1.0."""
    from brax.training.agents.ppo import networks as ppo_networks
    from flax import linen

    return functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=(64, 64),
        value_hidden_layer_sizes=(64, 64),
        activation=linen.tanh,
        distribution_type="normal",
        noise_std_type="log",
        init_noise_std=1.0,
        state_dependent_std=False,
    )


def _brax_config(args, num_envs: int, num_timesteps: int, num_epochs: int, samples: int) -> dict:
    """Brax PPO's arguments: the settings both trainers have as armjax's run sets them (SHARED)."""
    return dict(
        num_timesteps=num_timesteps,
        num_envs=num_envs,
        episode_length=100,
        learning_rate=SHARED["learning_rate"],
        entropy_cost=0.0,
        discounting=0.99,
        unroll_length=SHARED["rollout_length"],
        batch_size=num_envs // 8,
        num_minibatches=8,
        num_updates_per_batch=SHARED["num_epochs"],
        normalize_observations=True,
        reward_scaling=1.0,
        clipping_epsilon=0.2,
        gae_lambda=0.95,
        max_grad_norm=0.5,
        vf_loss_coefficient=0.5,
        normalize_advantage=True,
        num_evals=num_epochs,
        run_evals=args.brax_evals,
        num_eval_envs=args.brax_eval_envs,
        log_training_metrics=True,
        training_metrics_steps=samples,
        seed=args.seed,
    )


def _brax_timing(run: Run, points: list[tuple[float, float]], now: float) -> None:
    """Wall-clock, steps, and the steady-state train / compile split from the logged points."""
    run.wall_s = now
    run.env_steps = points[-1][1] if points else 0.0
    if len(points) >= 2:
        # steady-state rate between the first and last logged training steps
        run.train_s = (points[-1][0] - points[0][0]) * run.env_steps / (points[-1][1] - points[0][1])
        step_s = (points[-1][0] - points[0][0]) / (len(points) - 1)
        run.compile_s = max(0.0, points[0][0] - step_s)  # first step minus one step's time


def run_brax(args, num_envs: int, physics: str) -> Run:
    from brax.training import logger as brax_logger
    from brax.training.agents.ppo import train as ppo

    from armjax.adapters.brax import BraxReach

    class CountingLogger(brax_logger.EpisodeMetricsLogger):
        # Brax reports the mean over its last-100-episode buffer; the count
        # tells when that mean stands on enough episodes
        def log_metrics(self, pad=35):
            self._train_metrics_buffer["_episodes"].clear()
            self._train_metrics_buffer["_episodes"].append(len(self._ep_metrics_buffer["success"]))
            super().log_metrics(pad)

    ppo.metric_logger.EpisodeMetricsLogger = CountingLogger

    t0 = time.perf_counter()
    run = Run("brax", num_envs, physics, windowed=True)
    env = BraxReach(args.env, physics=physics)
    samples = num_envs * SHARED["rollout_length"]
    steps_per_epoch = samples * args.brax_steps_per_epoch
    num_epochs = max(2, math.ceil(args.brax_max_steps / steps_per_epoch))
    points: list[tuple[float, float]] = []

    def progress(step: int, metrics: dict) -> None:
        now = time.perf_counter() - t0
        if "episode/success" in metrics:  # training metrics, every training step
            if run.first_step_s is None:
                run.first_step_s = now
            points.append((now, float(step)))
            run.log(now, step, float(metrics["episode/success"]), float(metrics.get("episode/_episodes", 0)))
            return
        # host loop, after each epoch: the place where stopping is safe
        if "eval/episode_success" in metrics:
            run.extra.setdefault("eval", []).append((now, step, float(metrics["eval/episode_success"])))
        last = run.curve[-1] if run.curve else None
        if last:
            print(f"brax {num_envs:6d} {now:7.1f}s {int(last[1]):9d} steps  success {last[2]:.3f}", flush=True)
        if run.time_to()[0] is not None or now > args.brax_budget:
            raise _Stop

    network_factory = _brax_networks()
    config = _brax_config(args, num_envs, steps_per_epoch * (num_epochs - 1), num_epochs, samples)
    try:
        ppo.train(environment=env, network_factory=network_factory, progress_fn=progress, **config)
        run.notes = "ran to num_timesteps"
    except _Stop:
        run.notes = "" if run.time_to()[0] is not None else "stopped at budget"
    _brax_timing(run, points, time.perf_counter() - t0)
    run.extra["config"] = {k: v for k, v in config.items()}
    run.extra["network"] = "policy 64-64 tanh, value 64-64 tanh, normal (log σ, state-independent, init 1.0)"
    run.extra["compile_s_is_estimate"] = True
    return run


def _ratio(ra: dict, rb: dict, n: int, key: str) -> dict:
    return {
        "trainer": "ratio armjax/brax",
        "num_envs": n,
        "env_steps_per_s": ra["env_steps_per_s"] / rb["env_steps_per_s"] if rb["env_steps_per_s"] else None,
        key: rb[key] / ra[key] if ra[key] and rb[key] else None,
        "notes": "steps/s: armjax ÷ brax; time: brax ÷ armjax (None if either not reached)",
    }


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    on_cpu = jax.default_backend() == "cpu"
    p.add_argument("--env", default="arm_reach")
    p.add_argument("--envs", nargs="+", type=int, default=[32] if on_cpu else [4096, 16384])
    g = p.add_mutually_exclusive_group()
    g.add_argument("--gpu", dest="gpu", action="store_true", default=not on_cpu,
                   help="both on MJX (default when JAX's backend is not the CPU)")
    g.add_argument("--cpu", dest="gpu", action="store_false", help="armjax on `mujoco`, Brax on MJX")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--armjax-budget", type=float, default=120.0 if on_cpu else 300.0)
    p.add_argument("--armjax-max-steps", type=int, default=5_000_000 if on_cpu else 100_000_000)
    p.add_argument("--brax-budget", type=float, default=240.0 if on_cpu else 600.0)
    p.add_argument("--brax-max-steps", type=int, default=5_000_000 if on_cpu else 100_000_000)
    p.add_argument("--brax-steps-per-epoch", type=int, default=10,
                   help="training steps per Brax epoch (the granularity of stopping)")
    p.add_argument("--brax-evals", action="store_true", help="also run Brax's evaluator after each epoch")
    p.add_argument("--brax-eval-envs", type=int, default=128)
    p.add_argument("--skip-armjax", action="store_true")
    p.add_argument("--skip-brax", action="store_true")
    p.add_argument("--tag", default=None)
    return p.parse_args()


def main() -> None:
    args = _parse()

    shimmed = _install_device_put_replicated_shim()
    armjax_physics = "mjx" if args.gpu else "mujoco"
    load_before = load_average()
    runs: list[Run] = []
    ratios: list[dict] = []
    key = f"time_to_{int(TARGET * 100)}_s"

    def armjax_run(n: int, label: str) -> Run:
        cfg = dict(SHARED, num_envs=n, num_minibatches=8, total_env_steps=args.armjax_max_steps)
        r = run_armjax(args.env, armjax_physics, cfg, args.armjax_budget, label=label)
        if r.time_to()[0] is None:
            r.notes = "stopped at budget"
        print_table([{k: v for k, v in r.row().items() if k != "config"}])
        return r

    if not args.gpu and not args.skip_armjax and CPU_RECIPE_ENVS not in args.envs:
        runs.append(armjax_run(CPU_RECIPE_ENVS, "armjax (CPU recipe)"))
    for n in args.envs:
        a = None if args.skip_armjax else armjax_run(n, "armjax")
        b = None if args.skip_brax else run_brax(args, n, "mjx")
        runs += [r for r in (a, b) if r is not None]
        if b is not None:
            print_table([{k: v for k, v in b.row().items() if k != "config"}])
        if a and b:
            ratios.append(_ratio(a.row(), b.row(), n, key))

    rows = [r.row() for r in runs] + ratios
    print_table([{k: r.get(k) for k in ("trainer", "num_envs", "env_steps_per_s", "first_step_s", key, "max_success")} for r in rows])
    write_results(
        "compare_brax",
        rows,
        {"args": vars(args), "armjax_physics": armjax_physics, "brax_physics": "mjx", "target": TARGET,
         "min_episodes": MIN_EPISODES, "device_put_replicated_shim": shimmed},
        tag=args.tag,
        curves={f"{r.trainer}@{r.num_envs}": r.record() for r in runs},
        load_average={"before": load_before, "after": load_average()},
    )


if __name__ == "__main__":
    main()
