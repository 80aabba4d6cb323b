"""Fixed held-out scene sets and their evaluation: success, collisions, clearance.

    python -m armjax scenes runs/<name> [--episodes 1000] [--seed S] [--stochastic]

A scene set is the first states of `n` episodes drawn from a seed that no
training run uses (`HELDOUT_SEED`; training draws from PRNGKey(seed) with
small seeds): the same seed gives the same scenes on every machine and
backend, since scenes are drawn in JAX from the key alone. Every scene is
played once, without auto-reset; the minimum clearance over each episode
(the closest any link came to any obstacle) is recorded alongside the outcome.
The summary also breaks the failures down: collisions and how early they
happen, time-outs and how near they got, success per obstacle count.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from armjax.artifacts import Run
from armjax.config import make_env
from armjax.envs.base import Env, State
from armjax.evaluate import make_actor, reach_summary, rollout_episodes
from armjax.safety import SafetyRules, filtered_actor

HELDOUT_SEED = 7_000_001


def scene_set(env: Env, n: int, seed: int = HELDOUT_SEED) -> State:
    """The first states of `n` held-out episodes (the env config's own task)."""
    return env.reset_batch(jax.random.split(jax.random.PRNGKey(seed), n))


def play(
    env: Env, act: Callable[[State, jax.Array], jax.Array], scenes: State, key: jax.Array
) -> dict[str, jax.Array]:
    """Plays each scene once; per-episode success, collision, length, min clearance."""
    n = scenes.obs.shape[0]
    has_obstacles = "obstacles" in scenes.info
    inf = jnp.full(n, jnp.inf)

    def clearance(states: State) -> jax.Array:
        if not has_obstacles:
            return inf
        return jax.vmap(env.clearance)(states.physics.qpos, states.info["obstacles"])

    out, _ = rollout_episodes(env, act, key, n, states=scenes, track_min=clearance)
    out["min_clearance"] = out.pop("min_tracked")
    return out


def summarize(out: dict[str, jax.Array], scenes: State | None = None) -> dict[str, Any]:
    """Rates, clearance distribution and a breakdown of the failures; with
    `scenes` (the played scene set), success per obstacle count too."""
    out = {k: np.asarray(v) for k, v in jax.device_get(out).items()}
    c = out["min_clearance"]
    finite = c[np.isfinite(c)]
    summary = {
        "episodes": int(len(c)),
        "success_rate": float(out["success"].mean()),
        "collision_rate": float(out["collision"].mean()),
        "episode_length_mean": float(out["length"].mean()),
        "final_distance_mean": float(out["final_distance"].mean()),
    }
    if len(finite):
        # of the episodes that did not collide: how close they came
        ok = finite[finite >= 0] if (finite >= 0).any() else finite
        summary["min_clearance_percentiles_m"] = {
            str(p): float(np.percentile(ok, p)) for p in (1, 5, 25, 50, 75)
        }
        summary["min_clearance_hist_cm"] = np.histogram(
            np.clip(finite * 100, -1, 20), bins=np.arange(-1, 21, 1)
        )[0].tolist()
    summary.update(reach_summary(out))
    summary["failures"] = _failures(out, scenes)
    return summary


def _failures(out: dict[str, np.ndarray], scenes: State | None) -> dict[str, Any]:
    """Where the failures are: collisions (and how early), time-outs (and how
    near they got), success per obstacle count."""
    success, collision = out["success"] > 0, out["collision"] > 0
    timeout = ~success & ~collision

    def quartiles(x: np.ndarray) -> list[float] | None:
        return [float(q) for q in np.percentile(x, (25, 50, 75))] if len(x) else None

    report: dict[str, Any] = {
        "collisions": int(collision.sum()),
        "timeouts": int(timeout.sum()),
        "collision_step_quartiles": quartiles(out["length"][collision]),
        "timeout_final_distance_cm_quartiles": quartiles(100 * out["final_distance"][timeout]),
    }
    if scenes is not None and "obstacles" in scenes.info:
        count = np.asarray(scenes.info["obstacles"]["active"]).sum(-1)
        report["success_by_obstacle_count"] = {
            str(int(k)): float(success[count == k].mean()) for k in np.unique(count)
        }
    return report


def evaluate_run(
    run: Run, episodes: int = 1000, seed: int = HELDOUT_SEED, deterministic: bool = True,
    env: Env | None = None, safety: SafetyRules | None = None,
) -> dict[str, Any]:
    """A loaded run's policy (`armjax.artifacts.load_run`) on a held-out scene set.

    `env`: evaluate in this env instead of the run's own (same observation
    and action sizes), e.g. one with perturbed dynamics. `safety`: a
    `armjax.safety.SafetyRules` that every command passes through.
    """
    env = run.env if env is None else env

    def program(params: Any, obs_stats: Any, scenes: State, key: jax.Array) -> dict[str, jax.Array]:
        # the parameters are arguments, not constants: two policies of one
        # shape in one env share the compiled program (and its cache entry)
        act = make_actor(run.trainer, params, obs_stats, deterministic)
        if safety is not None:
            act = filtered_actor(env, act, safety)
        return play(env, act, scenes, key)

    scenes = scene_set(env, episodes, seed)
    out = jax.jit(program)(run.params, run.obs_stats, scenes, jax.random.PRNGKey(seed + 1))
    return summarize(out, scenes)


# the evaluation conditions of the robustness table, as env overrides (the
# `robust` group): dynamics the policy was not trained on (masses ±30%, two
# steps of latency, sensor and action noise), and the nominal arm with every
# sim-to-real option off (the frame history is the run's own)
PERTURBED: dict[str, Any] = {"robust": {
    "mass_scale": (0.7, 1.3),
    "damping_scale": None,
    "armature_scale": None,
    "gain_scale": None,
    "action_delay": (2, 2),
    "action_noise": 0.05,
    "obs_noise": {"qpos": 0.005, "qvel": 0.05, "target": 0.005, "obstacles": 0.005},
}}
NOMINAL: dict[str, Any] = {"robust": {
    "mass_scale": None,
    "damping_scale": None,
    "armature_scale": None,
    "gain_scale": None,
    "action_delay": (0, 0),
    "action_noise": 0.0,
    "obs_noise": {"qpos": 0.0, "qvel": 0.0, "target": 0.0, "obstacles": 0.0},
}}


def env_like(run: Run, **overrides: Any) -> Env:
    """The run's own env (task, observation layout, backend) with `overrides`."""
    return make_env(run.config, **overrides)
