"""Every action space on `arm_reach`, same env-step budget, seeds in parallel.

    python benchmarks/action_spaces.py                          # all spaces, 3 seeds
    python benchmarks/action_spaces.py --spaces continuous multi_discrete --steps 1e6

For each space, `--seeds` trainers run in one `jax.vmap` of
`trainer.iterate` over per-seed initial states (`--envs` arms each, `--steps` env steps each). Reported:
final deterministic success (the mode policy on `--episodes` fresh episodes
per seed, one episode each), env steps until the training success rate
(3-iteration moving average) first reaches 90% and 98% (mean over seeds;
empty unless every seed got there), and wall time including compilation.
Writes `results/action_spaces-<machine>.json` and `results/action_spaces.png`.
"""

from __future__ import annotations

import os

# fewer threads contending in XLA's pool (see run_space for the deadlock it
# made more likely); single-threaded Eigen is as fast for these small matrices
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from armjax import envs, spaces
from armjax.evaluate import make_actor, rollout_episodes
from armjax.ppo import PPOConfig, make_train
from benchmarks.common import RESULTS_DIR, print_table, write_results

FAMILIES = {
    "continuous": "continuous",
    "continuous_tanh": "continuous",
    "joint_steps": "discrete",
    "cartesian_steps": "discrete",
    "multi_discrete": "multi-discrete",
    "flat_discrete": "multi-discrete",
    "different_encoders": "multi-discrete",
    "separate": "multi-discrete",
    "h_ppo": "hybrid",
    "autoregressive": "hybrid",
    "separate_heads": "hybrid",
}


def first_crossing(success: np.ndarray, steps: np.ndarray, threshold: float, window: int = 3) -> float | None:
    """Env steps at which the moving-average success first reaches `threshold`."""
    if len(success) < window:
        return None
    smooth = np.convolve(success, np.ones(window) / window, mode="valid")
    hit = np.nonzero(smooth >= threshold)[0]
    return float(steps[hit[0] + window - 1]) if len(hit) else None


def run_space(env, name: str, cfg: PPOConfig, seeds: int, episodes: int) -> tuple[dict, dict]:
    space = spaces.make(name, env)
    trainer = make_train(env, space, cfg)
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    t0 = time.perf_counter()
    # seeds are initialized one by one and stacked: under vmap, the batched QR
    # of the orthogonal initializers (jaxlib's LAPACK ParallelBatchMap)
    # deadlocked on this 2-core machine's XLA thread pool
    init = jax.jit(trainer.init)
    state = jax.tree.map(lambda *xs: jax.numpy.stack(xs), *[init(k) for k in keys])
    iterate = jax.jit(jax.vmap(lambda s: trainer.iterate(s, cfg.num_iterations)))
    iterate = iterate.lower(state).compile()
    compile_s = time.perf_counter() - t0
    state, metrics = iterate(state)
    jax.block_until_ready(metrics)
    train_s = time.perf_counter() - t0 - compile_s

    def evaluate(params, obs_stats, key):
        act = make_actor(trainer, params, obs_stats, deterministic=True)
        return rollout_episodes(env, act, key, episodes)[0]["success"].mean()

    eval_keys = jax.random.split(jax.random.PRNGKey(10_000), seeds)
    det = np.asarray(jax.jit(jax.vmap(evaluate))(state.params, state.obs_stats, eval_keys))
    wall_s = time.perf_counter() - t0

    success = np.asarray(metrics["success_rate"])  # (seeds, iterations)
    steps = np.asarray(metrics["env_steps"])[0]
    row: dict = {"space": name, "family": FAMILIES.get(name, "?"), "det_success": float(det.mean()),
                 "det_success_min": float(det.min())}
    for thr in (0.9, 0.98):
        hits = [first_crossing(s, steps, thr) for s in success]
        reached = [h for h in hits if h is not None]
        row[f"steps_to_{int(thr * 100)}"] = float(np.mean(reached)) if len(reached) == seeds else None
        row[f"seeds_to_{int(thr * 100)}"] = f"{len(reached)}/{seeds}"
    row.update(train_success=float(success[:, -3:].mean()), wall_s=wall_s, compile_s=compile_s,
               steps_per_s=seeds * float(steps[-1]) / train_s)
    curve = {"env_steps": steps.tolist(), "success_rate": success.tolist(), "det_success": det.tolist()}
    return row, curve


def plot(curves: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = list(dict.fromkeys(FAMILIES.get(n, "?") for n in curves))
    fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 3.6), sharey=True, squeeze=False)
    for ax, group in zip(axes[0], groups):
        for name, c in curves.items():
            if FAMILIES.get(name, "?") != group:
                continue
            x = np.asarray(c["env_steps"]) / 1e6
            y = np.asarray(c["success_rate"])
            (line,) = ax.plot(x, y.mean(0), label=name, lw=1.5)
            ax.fill_between(x, y.min(0), y.max(0), color=line.get_color(), alpha=0.2, lw=0)
        ax.axhline(0.9, color="grey", ls=":", lw=0.8)
        ax.set_title(group)
        ax.set_xlabel("env steps per seed (M)")
        ax.legend(fontsize=8, loc="lower right")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("training success rate (mean, min–max over seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--spaces", nargs="+", default=list(spaces.SPACES), choices=list(spaces.SPACES))
    p.add_argument("--steps", type=float, default=500_000, help="env steps per seed")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--envs", type=int, default=512)
    p.add_argument("--episodes", type=int, default=512, help="evaluation episodes per seed")
    p.add_argument("--physics", default="mujoco")
    p.add_argument("--tag", default=None, help="results file tag (default: the machine)")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--update", action="store_true",
                   help="replace only these spaces' rows in the existing results file")
    p.add_argument("--worker", type=Path, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)

    cfg = PPOConfig(num_envs=args.envs, rollout_length=16, num_epochs=4, num_minibatches=8,
                    learning_rate=1e-3, hidden=(64, 64), total_env_steps=int(args.steps))
    if args.worker is not None:
        env = envs.make("arm_reach", physics=args.physics)
        row, curve = run_space(env, args.spaces[0], cfg, args.seeds, args.episodes)
        args.worker.write_text(json.dumps({"row": row, "curve": curve}))
        return

    rows, curves = [], {}
    common = ["--steps", str(args.steps), "--seeds", str(args.seeds), "--envs", str(args.envs),
              "--episodes", str(args.episodes), "--physics", args.physics]
    for i, name in enumerate(args.spaces):
        # one process per space: a fresh XLA runtime and MuJoCo batch each, so
        # one space's failure (or a runtime stuck in a previous one) costs only its row
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "result.json"
            cmd = [sys.executable, __file__, "--spaces", name, "--worker", str(out), *common]
            proc = subprocess.run(cmd, cwd=Path(__file__).resolve().parents[1])
            if proc.returncode != 0 or not out.exists():
                print(f"{name}: worker failed (exit {proc.returncode})", flush=True)
                rows.append({"space": name, "family": FAMILIES.get(name, "?"), "error": f"exit {proc.returncode}"})
                continue
            result = json.loads(out.read_text())
        rows.append(result["row"])
        curves[name] = result["curve"]
        print_table([result["row"]], header=i == 0)
    if args.update:
        from benchmarks.common import machine_tag

        old = json.loads((RESULTS_DIR / f"action_spaces-{args.tag or machine_tag()}.json").read_text())
        fresh = {r["space"]: r for r in rows}
        rows = [fresh.pop(r["space"], r) for r in old["rows"]] + list(fresh.values())
        curves = {**old["curves"], **curves}
        order = [r["space"] for r in rows]
        curves = {n: curves[n] for n in order if n in curves}
    config = {"env": "arm_reach", "physics": args.physics, "seeds": args.seeds,
              "eval_episodes": args.episodes, "ppo": dataclasses.asdict(cfg)}
    write_results("action_spaces", rows, config, tag=args.tag, curves=curves)
    if not args.no_plot:
        plot(curves, RESULTS_DIR / "action_spaces.png")


if __name__ == "__main__":
    main()
