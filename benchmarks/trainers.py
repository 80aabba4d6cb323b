"""The armjax side of the comparisons, and the record every trainer run produces.

Each trainer run yields a `Run`: its learning curve as (wall_s, env_steps,
success) points, wall-clock measured from before the trainer was built (so
compilation is included), plus the compile time on its own. `Run.row()` is
the results-table row; the curves go to the results file too, so the report
can plot success against wall-clock.
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Any

import jax

TARGET = 0.98
# a success figure counts toward the target only over this many episodes: the
# first iterations end few episodes (early successes only) and read high
MIN_EPISODES = 100


@dataclasses.dataclass
class Run:
    trainer: str
    num_envs: int
    physics: str
    # (wall_s, env_steps, success, episodes behind that success figure)
    curve: list[tuple[float, float, float, float]] = dataclasses.field(default_factory=list)
    compile_s: float | None = None
    # wall-clock of the first completed step (compilation included)
    first_step_s: float | None = None
    wall_s: float = 0.0
    env_steps: float = 0.0
    # wall time spent training, compile excluded (for steps/s)
    train_s: float = 0.0
    notes: str = ""
    # the trainer's success figures already average over >= MIN_EPISODES
    # episodes (Brax's last-100 buffer); otherwise they are pooled below
    windowed: bool = False
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    def log(self, wall: float, steps: float, success: float, episodes: float) -> None:
        self.curve.append((float(wall), float(steps), float(success), float(episodes)))

    def pooled(self) -> list[tuple[float, float, float, float]]:
        """The curve with each point's success pooled over the latest points
        until at least MIN_EPISODES episodes: with few envs one iteration
        ends only a handful of episodes. Points short of that are dropped."""
        if self.windowed:
            return [c for c in self.curve if c[3] >= MIN_EPISODES]
        out = []
        for i, (wall, steps, _, _) in enumerate(self.curve):
            hits = eps = 0.0
            for _, _, success, episodes in reversed(self.curve[: i + 1]):
                hits += success * episodes
                eps += episodes
                if eps >= MIN_EPISODES:
                    out.append((wall, steps, hits / eps, eps))
                    break
        return out

    def time_to(self, target: float = TARGET) -> tuple[float | None, float | None]:
        for wall, steps, success, _ in self.pooled():
            if success >= target:
                return wall, steps
        return None, None

    def row(self, target: float = TARGET) -> dict[str, Any]:
        t, s = self.time_to(target)
        successes = [c[2] for c in self.pooled()]
        return {
            "trainer": self.trainer,
            "physics": self.physics,
            "num_envs": self.num_envs,
            "env_steps": self.env_steps,
            "wall_s": self.wall_s,
            "compile_s": self.compile_s,
            "first_step_s": self.first_step_s,
            "env_steps_per_s": self.env_steps / self.train_s if self.train_s > 0 else None,
            "env_steps_per_s_incl_compile": self.env_steps / self.wall_s if self.wall_s > 0 else None,
            f"time_to_{int(target * 100)}_s": t,
            f"steps_to_{int(target * 100)}": s,
            "max_success": max(successes) if successes else None,
            "final_success": successes[-1] if successes else None,
            "notes": self.notes,
            **self.extra,
        }

    def record(self) -> list[tuple[float, float, float, float]]:
        """The curve as stored in results files: pooled success (see `pooled`)."""
        return self.pooled()


def run_armjax(
    env_name: str,
    physics: str,
    cfg_kwargs: dict[str, Any],
    budget_s: float,
    chunk: int = 5,
    seed: int = 0,
    target: float = TARGET,
    stop_at_target: bool = True,
    label: str = "armjax",
) -> Run:
    """Trains armjax PPO in chunks of `chunk` iterations until `target` training
    success, `total_env_steps` or `budget_s` wall seconds, whichever is first.

    The compiled chunk is timed on its own (`compile_s`); each iteration's
    point on the curve carries the wall time at the end of its chunk, so the
    time to target is never earlier than the host could have seen it.
    """
    from armjax import envs, spaces
    from armjax.ppo import PPOConfig, make_train

    t0 = time.perf_counter()
    env = envs.make(env_name, physics=physics)
    space = spaces.make("continuous", env)
    cfg = PPOConfig(**cfg_kwargs)
    tr = make_train(env, space, cfg)
    t_c = time.perf_counter()
    ts = jax.jit(tr.init)(jax.random.PRNGKey(seed))
    step = jax.jit(tr.iterate, static_argnums=1).lower(ts, chunk).compile()
    jax.block_until_ready(ts)
    run = Run(label, cfg.num_envs, physics, compile_s=time.perf_counter() - t_c)
    run.extra["config"] = dataclasses.asdict(cfg)
    iters = 0
    while iters < cfg.num_iterations:
        t1 = time.perf_counter()
        ts, metrics = step(ts)  # chunk is baked into the compiled call
        metrics = jax.device_get(metrics)
        now = time.perf_counter()
        run.train_s += now - t1
        iters += chunk
        if run.first_step_s is None:
            run.first_step_s = now - t0
        for sr, st, ep in zip(metrics["success_rate"], metrics["env_steps"], metrics["episodes"]):
            run.log(now - t0, st, sr, ep)
        run.env_steps = float(metrics["env_steps"][-1])
        run.wall_s = now - t0
        reached = run.time_to(target)[0] is not None
        if (reached and stop_at_target) or run.wall_s > budget_s:
            break
    return run


def load_average() -> list[float]:
    """1/5/15-minute load: the machine is shared, so the results record it."""
    try:
        return list(os.getloadavg())
    except OSError:
        return []
