"""armjax PPO vs Stable-Baselines3 PPO (PyTorch, CPU) on arm_reach, back to back.

    python benchmarks/compare_sb3.py                      # defaults below, ~12 min on 2 cores
    python benchmarks/compare_sb3.py --sb3-envs 8 --sb3-budget 300

Both trainers run in this process, one after the other, on the same task:

* armjax: `make_train` with its CPU recipe (1024 envs, `mujoco` physics,
  16-step rollouts, 4 epochs × 8 minibatches, lr 1e-3, MLP 64-64 tanh,
  separate actor/critic, observation normalization).
* SB3: `PPO("MlpPolicy")` the way the PyBullet/PyTorch tutorials run it: 8–16
  envs (here the Gymnasium adapter's `ArmReachVectorEnv`, i.e. the same
  MuJoCo C batch, behind a thin SB3 `VecEnv`), MLP 256-128 tanh for policy
  and value, `VecNormalize` on observations. Its rollout is sized so one
  update sees the same samples as armjax's (n_envs × n_steps = 16384, 8
  minibatches, 4 epochs) with the same lr, γ, λ, clip, value coef, grad-norm.
  torch runs one thread (`--torch-threads`), the fastest setting on 2 cores.
  `--sb3-recipe tutorial` instead runs SB3 the way the seed write-up and
  SB3's defaults do: 2048-step rollouts per env, 10 epochs of 256-sample
  minibatches, lr 3e-4 (more gradient steps per sample, hence slower).
* raw: `mujoco.batch.Batch` stepping the same model at both env counts, the
  physics ceiling.

Success is the training success rate: the fraction of episodes ending in an
iteration (armjax) or rollout (SB3) that reached the target. Each side stops
at the first such figure ≥ 0.98 or at its wall budget.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

# runnable as a script from the repo root as well as with -m
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.common import machine_tag, print_table, write_results
from benchmarks.trainers import MIN_EPISODES, TARGET, Run, load_average, run_armjax

ARMJAX_CFG = dict(
    num_envs=1024,
    rollout_length=16,
    num_epochs=4,
    num_minibatches=8,
    learning_rate=1e-3,
    total_env_steps=2_000_000,
)


def make_sb3_vec_env(num_envs: int, env_name: str, seed: int):
    """The Gymnasium adapter's batch as an SB3 `VecEnv` (SB3 has its own API)."""
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    from armjax.adapters.gymnasium import ArmReachVectorEnv

    class ArmjaxSB3VecEnv(VecEnv):
        def __init__(self):
            self.vec = ArmReachVectorEnv(num_envs, env_name=env_name)
            super().__init__(num_envs, self.vec.single_observation_space, self.vec.single_action_space)
            self._actions: np.ndarray | None = None
            self._seed = seed

        def reset(self) -> np.ndarray:
            obs, _ = self.vec.reset(seed=self._seed)
            self._seed += 1
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = actions

        def step_wait(self):
            obs, reward, terminated, truncated, info = self.vec.step(self._actions)
            dones = terminated | truncated
            infos: list[dict[str, Any]] = [{} for _ in range(num_envs)]
            if dones.any():
                final = info["final_info"]
                for i in np.flatnonzero(dones):
                    # SB3 bootstraps truncated episodes from terminal_observation
                    infos[i] = {
                        "terminal_observation": info["final_obs"][i],
                        "TimeLimit.truncated": bool(truncated[i]),
                        "is_success": bool(final["is_success"][i]),
                    }
            return obs, reward.astype(np.float32), dones, infos

        def close(self) -> None:
            self.vec.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.vec, attr_name)] * len(self._get_indices(indices))

        def set_attr(self, attr_name, value, indices=None):
            setattr(self.vec, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(self.vec, method_name)(*args, **kwargs)] * len(self._get_indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))

    return ArmjaxSB3VecEnv()


SB3_RECIPES = ("matched", "tutorial")


def sb3_hyperparameters(recipe: str, n_envs: int, samples: int) -> dict[str, Any]:
    """SB3 PPO settings: `matched` to armjax's update, or the `tutorial` recipe."""
    common = dict(gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5)
    if recipe == "matched":
        return dict(learning_rate=1e-3, n_steps=samples // n_envs, batch_size=samples // 8, n_epochs=4, **common)
    if recipe == "tutorial":
        return dict(learning_rate=3e-4, n_steps=2048, batch_size=256, n_epochs=10, **common)
    raise ValueError(f"--sb3-recipe {recipe!r}; choose one of {SB3_RECIPES}")


def _success_log(run: Run, t0: float, budget: float):
    """An SB3 callback: success over the episodes that ended in each rollout; stops at target or budget."""
    from stable_baselines3.common.callbacks import BaseCallback

    class SuccessLog(BaseCallback):
        def __init__(self):
            super().__init__()
            self.ended = 0
            self.succeeded = 0
            self.stop = False

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if done:
                    self.ended += 1
                    self.succeeded += int(info.get("is_success", False))
            if run.first_step_s is None:
                run.first_step_s = time.perf_counter() - t0
            return not self.stop and time.perf_counter() - t0 < budget

        def _on_rollout_end(self) -> None:
            now = time.perf_counter() - t0
            rate = self.succeeded / max(self.ended, 1)
            run.log(now, self.num_timesteps, rate, self.ended)
            print(f"sb3 {now:7.1f}s {self.num_timesteps:9d} steps  success {rate:.3f}", flush=True)
            self.ended = self.succeeded = 0
            if run.time_to()[0] is not None:
                self.stop = True  # the next _on_step ends learn()

    return SuccessLog()


def run_sb3(args) -> Run:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    # JAX/MuJoCo (the env) and torch share the cores: one torch thread was
    # about 4x faster than torch's default on 2 cores (oversubscription)
    torch.set_num_threads(args.torch_threads)
    t0 = time.perf_counter()
    n = args.sb3_envs
    hp = sb3_hyperparameters(args.sb3_recipe, n, args.sb3_samples)
    venv = VecNormalize(make_sb3_vec_env(n, args.env, args.seed), norm_obs=True, norm_reward=False, gamma=0.99)
    run = Run(f"sb3 ({args.sb3_recipe})", n, "mujoco")
    run.extra["torch_threads"] = torch.get_num_threads()

    model = PPO(
        "MlpPolicy",
        venv,
        **hp,
        policy_kwargs=dict(net_arch=dict(pi=[256, 128], vf=[256, 128]), activation_fn=torch.nn.Tanh),
        device="cpu",
        seed=args.seed,
        verbose=0,
    )
    t_learn = time.perf_counter()
    model.learn(total_timesteps=args.sb3_max_steps, callback=_success_log(run, t0, args.sb3_budget))
    now = time.perf_counter()
    run.wall_s = now - t0
    run.train_s = now - t_learn
    run.env_steps = float(model.num_timesteps)
    run.compile_s = 0.0  # nothing compiled on the torch side
    run.extra["config"] = dict(
        n_envs=n, **hp, net_arch="pi=[256,128], vf=[256,128], tanh", normalize="VecNormalize(norm_obs)",
    )
    run.notes = "stopped at budget" if run.time_to()[0] is None else ""
    venv.close()
    return run


def raw_rows(env_name: str, env_counts: list[int], steps: int = 200) -> list[dict]:
    from armjax import envs
    from benchmarks.env_throughput import raw_batch_runner

    env = envs.make(env_name, physics="mujoco")
    rows = []
    for n in env_counts:
        fn = raw_batch_runner(env, n, steps)
        fn()  # warm-up
        times = []
        for _ in range(5):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        rows.append({"trainer": "raw mujoco.batch", "physics": "mujoco", "num_envs": n,
                     "env_steps_per_s": n * steps / float(np.median(times))})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="arm_reach")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--armjax-budget", type=float, default=180.0, help="wall seconds")
    p.add_argument("--sb3-envs", type=int, default=16)
    p.add_argument("--sb3-samples", type=int, default=16384, help="samples per SB3 update (n_envs × n_steps)")
    p.add_argument("--sb3-budget", type=float, default=600.0, help="wall seconds")
    p.add_argument("--sb3-max-steps", type=int, default=20_000_000)
    p.add_argument("--sb3-recipe", default="matched", choices=SB3_RECIPES)
    p.add_argument("--torch-threads", type=int, default=1)
    p.add_argument("--skip-sb3", action="store_true")
    p.add_argument("--tag", default=None)
    args = p.parse_args()

    load_before = load_average()
    raw = raw_rows(args.env, sorted({args.sb3_envs, ARMJAX_CFG["num_envs"]}))
    print_table(raw)
    runs = [run_armjax(args.env, "mujoco", {**ARMJAX_CFG}, args.armjax_budget)]
    print_table([runs[0].row()])
    if not args.skip_sb3:
        runs.append(run_sb3(args))
    rows = [r.row() for r in runs]
    by = {r["trainer"].split(" ")[0]: r for r in rows}
    if "sb3" in by:
        a, s = by["armjax"], by["sb3"]
        key = f"time_to_{int(TARGET * 100)}_s"
        rows.append({
            "trainer": "ratio armjax/sb3",
            "env_steps_per_s": a["env_steps_per_s"] / s["env_steps_per_s"],
            key: (s[key] / a[key]) if a[key] and s[key] else None,
            "notes": "steps/s: armjax ÷ sb3; time: sb3 ÷ armjax (None if either not reached)",
        })
    print_table([{k: r.get(k) for k in ("trainer", "num_envs", "env_steps_per_s", f"time_to_{int(TARGET*100)}_s", "max_success")} for r in rows])
    write_results(
        "compare_sb3",
        rows + raw,
        {"args": vars(args), "armjax": ARMJAX_CFG, "target": TARGET, "min_episodes": MIN_EPISODES},
        tag=args.tag or (None if args.sb3_recipe == "matched" else f"{machine_tag()}-{args.sb3_recipe}"),
        curves={r.trainer: r.record() for r in runs},
        load_average={"before": load_before, "after": load_average()},
    )


if __name__ == "__main__":
    main()
