"""Online adaptation: record a policy on a mismatched arm, identify the
mismatch, fine-tune around it, and compare before and after.

    python -m armjax deploy adapt runs/foo --mismatch mass_scale=1.3,latency=2

1. `record`: the run's deterministic policy drives `SimRobot` (MuJoCo C at the
   servo rate, the mismatch applied) in closed loop, observing through the
   robot side's `TaskModel`; each episode's servo-rate `Trace` is kept.
2. `identify`: from logged states, MuJoCo C re-simulates short windows under
   the logged commands with candidate parameters; latency (whole policy
   steps) is searched, the continuous scales are fitted by Levenberg-Marquardt
   in log space. Returns the estimate and its residual.
3. `finetune`: the run's own config (`armjax.config.compose` of its preset
   plus every setting it changed), started from its checkpoint
   (`init_from`), with the dynamics randomised around the estimate.
4. `evaluate`: held-out scenes on the nominal and the mismatched arm (fixed
   dynamics, as `benchmarks/robustness.py` does), for both policies.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import shlex
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from armjax import runner, scenes
from armjax.artifacts import Run, load_run, read_config
from armjax.config import TrainConfig, compose, to_dict
from armjax.deploy.observe import Scene, TaskModel, scenes_from_states
from armjax.deploy.robot import Mismatch, SimRobot, Trace, apply_mismatch, servo_substeps, whole_ratio

MISMATCH_KEYS = tuple(f.name for f in dataclasses.fields(Mismatch))
SCALES = ("mass_scale", "damping_scale", "armature_scale", "gain_scale")
# armature adds to the same inertia a heavier link does: fitted together with
# mass they trade off, so it is fitted only on request
DEFAULT_FIT = ("mass_scale", "damping_scale", "gain_scale")
# scenes the recording plays: drawn from a seed neither training (small
# seeds) nor the held-out evaluation (scenes.HELDOUT_SEED) uses
RECORD_SEED = 7_100_003
SCALE_BOUNDS = (0.25, 4.0)
# rad, rad/s: reading noise below this is float and fit error, not a sensor
NOISE_FLOOR = (1e-4, 1e-3)


# ------------------------------------------------------------------ mismatch
def parse_mismatch(text: str) -> Mismatch:
    """`"mass_scale=1.3,latency=2"` as a `Mismatch`; one error naming a bad key or value."""
    values: dict[str, Any] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep:
            raise ValueError(f"--mismatch item {item!r}: expected key=value; valid keys: {', '.join(MISMATCH_KEYS)}")
        if key not in MISMATCH_KEYS:
            raise ValueError(f"unknown mismatch key {key!r}; valid keys: {', '.join(MISMATCH_KEYS)}")
        try:
            number = float(raw)
        except ValueError:
            raise ValueError(f"mismatch {key}={raw!r}: not a number") from None
        if key == "latency" and number != int(number):
            raise ValueError(f"mismatch latency={raw!r}: a whole number of policy steps")
        values[key] = int(number) if key == "latency" else number
    return Mismatch(**values)


def describe(m: Mismatch) -> str:
    """The fields that differ from the trained arm, as `parse_mismatch` reads them."""
    nominal = Mismatch()
    parts = [f"{k}={getattr(m, k):.4g}" for k in MISMATCH_KEYS if getattr(m, k) != getattr(nominal, k)]
    return ",".join(parts) or "nominal"


# ----------------------------------------------------------------- recording
def _episode(robot: SimRobot, task: TaskModel, policy: Callable[[np.ndarray], np.ndarray], scene: Scene,
             episode_length: int) -> Trace | None:
    """One scene played by `policy` on `robot` as the deployed loop plays it
    (observation, command and outcome from `task`, the env's twin); its trace,
    or None if the task refuses the scene. The episode ends as the env ends
    it, judged on the simulated arm's true state, not its noisy readings."""
    if task.start(scene) is not None:
        return None
    start = np.asarray(scene.start, np.float64)
    robot.reset(start)
    ctrl, action = start[: robot.nu].copy(), np.zeros(robot.nu)
    for step in range(episode_length):
        r = robot.read()
        action = policy(task.observe(r.qpos, r.qvel, ctrl, action, step))
        ctrl = task.command(ctrl, action, step)
        for _ in range(robot.ticks_per_step):
            robot.command(ctrl)
        _, world, own, success = task.judge(robot.true_state().qpos, step + 1)
        if success or world < 0 or own < 0:
            break
    return robot.trace()


def record(run: Run, mismatch: Mismatch, episodes: int = 32, seed: int = RECORD_SEED) -> list[Trace]:
    """The run's deterministic policy on `SimRobot` with `mismatch`: one
    servo-rate `Trace` per scene of a scene set drawn from `seed`."""
    env = run.env
    robot = SimRobot(env.model, mismatch, ctrl_dt=run.config.env.ctrl_dt, realtime=False, seed=seed)
    act = jax.jit(lambda obs: run.trainer.act(run.params, run.obs_stats, obs[None])[0])
    policy = lambda obs: np.asarray(act(jnp.asarray(obs)), np.float64)  # noqa: E731
    task = TaskModel(env)
    played = (_episode(robot, task, policy, s, env.episode_length)
              for s in scenes_from_states(scenes.scene_set(env, episodes, seed)))
    return [t for t in played if t is not None]


# ------------------------------------------------------------ identification
@dataclasses.dataclass(frozen=True)
class Windows:
    """Short stretches of the traces to re-simulate: start states, the
    commands sent during each, and the readings that follow them."""

    qpos0: np.ndarray  # (W, nu)
    qvel0: np.ndarray  # (W, nu)
    command: np.ndarray  # (W, H + max_delay, nu): sent from max_delay ticks before the start
    qpos: np.ndarray  # (W, H, nu): readings after each tick
    qvel: np.ndarray  # (W, H, nu)


def servo_period(traces: Sequence[Trace]) -> float:
    """The traces' common tick (s), from their stamps."""
    steps = np.concatenate([np.diff(t.stamp) for t in traces if len(t.stamp) > 1] or [np.zeros(0)])
    if not len(steps):
        raise ValueError("the traces hold fewer than two readings each: nothing to identify from")
    dt = float(np.median(steps))
    if not (dt > 0 and np.allclose(steps, dt, rtol=1e-3, atol=1e-9)):
        raise ValueError(f"trace stamps are not evenly spaced (median tick {dt} s): "
                         "identification needs one servo rate")
    return dt


def windows(traces: Sequence[Trace], horizon: int, max_delay: int, limit: int = 400) -> Windows:
    """Up to `limit` windows of `horizon` ticks, evenly spread over the traces,
    each starting late enough that every candidate delay up to `max_delay`
    ticks has a logged command to apply (the hold before the first is unknown)."""
    starts = [(k, i) for k, t in enumerate(traces) for i in range(max_delay, len(t.stamp) - horizon)]
    if not starts:
        raise ValueError(f"the traces are too short: each needs more than {max_delay + horizon} readings")
    chosen = [starts[j] for j in np.unique(np.linspace(0, len(starts) - 1, min(limit, len(starts))).astype(int))]
    take = lambda f: np.stack([f(traces[k], i) for k, i in chosen])  # noqa: E731
    return Windows(
        qpos0=take(lambda t, i: t.qpos[i]), qvel0=take(lambda t, i: t.qvel[i]),
        command=take(lambda t, i: t.command[i - max_delay: i + horizon]),
        qpos=take(lambda t, i: t.qpos[i + 1: i + 1 + horizon]), qvel=take(lambda t, i: t.qvel[i + 1: i + 1 + horizon]))


class Resimulation:
    """MuJoCo C re-simulating the windows under candidate mismatches, all
    candidates and windows in one `mujoco.rollout` call."""

    def __init__(self, model: mujoco.MjModel, w: Windows, servo_dt: float, ticks_per_step: int, max_delay: int):
        self.model, self.w, self.ticks_per_step, self.max_delay = model, w, ticks_per_step, max_delay
        self.timestep, self.substeps = servo_substeps(model.opt.timestep, servo_dt)
        if not model.nq == model.nv == model.nu == w.qpos0.shape[1]:
            raise ValueError(f"identification needs one actuated hinge per joint: the model has nq={model.nq}, "
                             f"nv={model.nv}, nu={model.nu}, the traces {w.qpos0.shape[1]} joints")
        spec = mujoco.mjtState
        self.spec = spec.mjSTATE_FULLPHYSICS
        self.qpos_at = mujoco.mj_stateSize(model, spec.mjSTATE_TIME)
        template = np.zeros(mujoco.mj_stateSize(model, self.spec))
        data = mujoco.MjData(model)
        mujoco.mj_getState(model, data, template, self.spec)
        x0 = np.tile(template, (len(w.qpos0), 1))
        x0[:, self.qpos_at: self.qpos_at + model.nq] = w.qpos0
        x0[:, self.qpos_at + model.nq: self.qpos_at + model.nq + model.nv] = w.qvel0
        self.x0 = x0
        # one MjData per rollout thread: the 2-core machines this runs on
        self._data = [mujoco.MjData(model) for _ in range(2)]

    def _model(self, m: Mismatch) -> mujoco.MjModel:
        out = apply_mismatch(self.model, m)
        out.opt.timestep = self.timestep
        return out

    def gaps(self, candidates: Sequence[Mismatch]) -> tuple[np.ndarray, np.ndarray]:
        """(C, W, H, nu) re-simulated minus logged joint angles (rad) and velocities (rad/s)."""
        w, n, h = self.w, len(self.w.qpos0), self.w.qpos.shape[1]
        models, controls = [], []
        for m in candidates:
            delay = int(m.latency) * self.ticks_per_step
            applied = w.command[:, self.max_delay - delay: self.max_delay - delay + h]
            controls.append(np.repeat(applied, self.substeps, axis=1))
            models += [self._model(m)] * n
        state, _ = mj_rollout.rollout(models, self._data, np.tile(self.x0, (len(candidates), 1)),
                                      np.concatenate(controls))
        state = state[:, self.substeps - 1:: self.substeps].reshape(len(candidates), n, h, -1)
        q = state[..., self.qpos_at: self.qpos_at + self.model.nq]
        v = state[..., self.qpos_at + self.model.nq: self.qpos_at + self.model.nq + self.model.nv]
        return q - w.qpos, v - w.qvel

    def errors(self, candidates: Sequence[Mismatch]) -> np.ndarray:
        """(C, N): `gaps` in one vector per candidate, velocities weighted by
        half a policy step (rad/s × s) so both kinds count in radians."""
        dq, dv = self.gaps(candidates)
        weight = self.ticks_per_step * self.timestep * self.substeps / 2
        return np.concatenate([dq.reshape(len(dq), -1), weight * dv.reshape(len(dv), -1)], axis=1)


def _candidate(theta: np.ndarray, fit: Sequence[str], latency: int) -> Mismatch:
    return Mismatch(**{k: float(np.exp(t)) for k, t in zip(fit, theta)}, latency=latency)


def _fit_scales(sim: Resimulation, fit: Sequence[str], latency: int, iterations: int = 12
                ) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt over the log scales at one latency: (log scales, mean squared error)."""
    theta, lam, eps = np.zeros(len(fit)), 1e-2, 1e-3
    lo, hi = np.log(SCALE_BOUNDS)
    if not fit:
        return theta, float(np.mean(sim.errors([_candidate(theta, fit, latency)])[0] ** 2))
    for _ in range(iterations):
        probes = [theta] + [theta + eps * e for e in np.eye(len(fit))]
        err = sim.errors([_candidate(t, fit, latency) for t in probes])
        r0, jac = err[0], (err[1:] - err[0]) / eps
        cost = float(np.mean(r0 ** 2))
        a, g = jac @ jac.T, jac @ r0
        while lam < 1e6:
            step = np.linalg.solve(a + lam * np.diag(np.diag(a) + 1e-12), -g)
            trial = np.clip(theta + step, lo, hi)
            trial_cost = float(np.mean(sim.errors([_candidate(trial, fit, latency)])[0] ** 2))
            if trial_cost < cost:
                theta, lam = trial, max(lam / 10, 1e-6)
                break
            lam *= 10
        else:
            break  # no step lowers the error: converged
        if np.max(np.abs(step)) < 1e-4:
            break
    return theta, float(np.mean(sim.errors([_candidate(theta, fit, latency)])[0] ** 2))


def sensor_noise(sim: Resimulation, estimate: Mismatch) -> tuple[float, float]:
    """(joint-angle, velocity) reading noise std under `estimate`: the gaps
    after each window's first policy step, where the noise of the logged
    start state has died out in the servos and what is left is the readings'
    own; below `NOISE_FLOOR` they count as none (float and fit error)."""
    dq, dv = sim.gaps([estimate])
    settled = slice(sim.ticks_per_step, None)
    q, v = (float(np.sqrt(np.mean(d[:, :, settled] ** 2))) for d in (dq, dv))
    return (q if q > NOISE_FLOOR[0] else 0.0), (v if v > NOISE_FLOOR[1] else 0.0)


def identify(traces: Sequence[Trace], model: mujoco.MjModel, *, ctrl_dt: float = 0.02, max_latency: int = 3,
             fit: Sequence[str] = DEFAULT_FIT, refine: int = 2, horizon: int = 5, limit: int = 150
             ) -> tuple[Mismatch, float]:
    """(the estimated mismatch, its residual): the parameters whose MuJoCo C
    re-simulation of the logged windows best matches the logged readings.

    `model`: the trained arm (`run.env.model`). Each of up to `limit` windows
    starts from a logged state and runs `horizon` policy steps of `ctrl_dt`
    under the logged commands: several steps, so that the noise of the start
    state (which a one-step fit would read as lighter links) fades out in the
    servos. Latency, in whole policy steps, is searched over
    0..`max_latency`: each is scored at the nominal scales (a wrong delay
    costs far more than a wrong mass), and the `refine` best have the scales
    in `fit` fitted. The residual is the fit's RMS error (rad; velocities
    weighted by half a policy step); the sensor noise comes from `sensor_noise`.
    """
    bad = sorted(set(fit) - set(SCALES))
    if bad:
        raise ValueError(f"cannot fit {bad}; fittable: {', '.join(SCALES)}")
    servo_dt = servo_period(traces)
    ticks = whole_ratio(ctrl_dt, servo_dt, "ctrl_dt (policy period) / the traces' servo tick")
    w = windows(traces, horizon * ticks, max_latency * ticks, limit)
    sim = Resimulation(model, w, servo_dt, ticks, max_latency * ticks)
    screen = sim.errors([Mismatch(latency=L) for L in range(max_latency + 1)])
    order = np.argsort(np.mean(screen ** 2, axis=1))[: max(1, refine)]
    fits = {int(L): _fit_scales(sim, fit, int(L)) for L in order}
    best = min(fits, key=lambda L: fits[L][1])
    estimate = _candidate(fits[best][0], fit, best)
    q_noise, v_noise = sensor_noise(sim, estimate)
    return dataclasses.replace(estimate, qpos_noise=q_noise, qvel_noise=v_noise), math.sqrt(fits[best][1])


# --------------------------------------------------------------- fine-tuning
def _hydra_value(v: Any) -> str:
    """A plain config value as a Hydra override's value."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_hydra_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ",".join(f"{k}:{_hydra_value(x)}" for k, x in v.items()) + "}"
    return json.dumps(str(v))  # quoted: a string never parses as another type


def _flat(cfg: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in cfg.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) and v else {f"{prefix}{k}": v})
    return out


# the sections of a run's config that define its task and trainer; the rest
# (names, directories, logging) belong to the run, not to its policy
CARRIED = ("env.", "ppo.", "action_space.options.")


def run_overrides(saved: TrainConfig) -> list[str]:
    """Overrides under which `compose` rebuilds `saved`'s task and trainer:
    its presets, and every carried setting that differs from them. The
    curriculum is left out: the policy has passed it, and fine-tuning starts
    on the full task (a first stage would only cost steps)."""
    presets = [f"env={saved.env.name}", f"action_space={saved.action_space.name}", "curriculum=none"]
    base = _flat(to_dict(compose(presets)))
    changed = [f"{k}={_hydra_value(v)}" for k, v in _flat(to_dict(saved)).items()
               if k.startswith(CARRIED) and k not in ("env.name", "ppo.total_env_steps")
               and base.get(k, object()) != v]
    return presets + changed


def randomised_around(estimate: Mismatch, fit: Sequence[str], spread: float, latency_spread: int) -> list[str]:
    """env overrides: each fitted scale drawn in estimate × [1 - spread, 1 + spread],
    the delay in [L - latency_spread, L + latency_spread], and the estimated
    sensor noise."""
    if not 0 <= spread < 1 or latency_spread < 0:
        raise ValueError(f"spread={spread} must be in [0, 1) and latency_spread={latency_spread} >= 0")
    out = [f"env.robust.{k}={_hydra_value([round(getattr(estimate, k) * f, 4) for f in (1 - spread, 1 + spread)])}"
           for k in fit]
    lat = int(estimate.latency)
    out.append(f"env.robust.action_delay=[{max(0, lat - latency_spread)},{lat + latency_spread}]")
    for key, field in (("qpos", "qpos_noise"), ("qvel", "qvel_noise")):
        if getattr(estimate, field) > 0:
            out.append(f"env.robust.obs_noise.{key}={round(getattr(estimate, field), 5)}")
    return out


def finetune_overrides(run_dir: Path, estimate: Mismatch, *, steps: float, fit: Sequence[str] = DEFAULT_FIT,
                       spread: float = 0.1, latency_spread: int = 0, run_name: str | None = None,
                       extra: Sequence[str] = ()) -> list[str]:
    """`python train.py` overrides of a fine-tune of `run_dir`'s policy
    (`init_from`) with the dynamics randomised around `estimate`; `extra`:
    further overrides, applied last."""
    saved = read_config(run_dir)
    name = run_name or f"{Path(run_dir).name}-adapt-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    return run_overrides(saved) + randomised_around(estimate, fit, spread, latency_spread) + [
        f"init_from={_hydra_value(str(run_dir))}", f"ppo.total_env_steps={float(steps)!r}", f"seed={saved.seed}",
        f"run_name={_hydra_value(name)}", f"runs_dir={_hydra_value(str(Path(run_dir).parent))}",
        # the 2x2 table (`evaluate`) is the fine-tune's evaluation
        "eval_episodes=0", *extra]


def finetune_config(run_dir: Path, estimate: Mismatch, **options: Any) -> TrainConfig:
    """The composed config of `finetune_overrides(run_dir, estimate, **options)`."""
    return compose(finetune_overrides(run_dir, estimate, **options))


def finetune(cfg: TrainConfig) -> Path:
    """Trains the composed fine-tune config; its run directory."""
    return Path(runner.train(cfg)["run_dir"])


# ---------------------------------------------------------------- evaluation
def arm_overrides(m: Mismatch) -> dict[str, Any]:
    """The env settings of the arm `m` describes, as fixed dynamics (the
    robustness table's way): every scale at its value, the delay fixed, the
    sensor noise as observation noise, nothing else randomised."""
    nominal = scenes.NOMINAL["robust"]
    fixed = {k: (None if getattr(m, k) == 1.0 else (getattr(m, k),) * 2) for k in SCALES}
    noise = {**nominal["obs_noise"], "qpos": m.qpos_noise, "qvel": m.qvel_noise}
    return {"robust": {**nominal, **fixed, "action_delay": (int(m.latency),) * 2, "obs_noise": noise}}


def evaluate(policies: dict[str, Run], mismatch: Mismatch, episodes: int = 1000) -> list[dict[str, Any]]:
    """Each policy on the held-out scenes of the nominal and of the mismatched
    arm: one row per (policy, arm) with success and collision rates."""
    arms = {"nominal": scenes.NOMINAL, "mismatched": arm_overrides(mismatch)}
    rows = []
    for label, run in policies.items():
        for arm, overrides in arms.items():
            res = scenes.evaluate_run(run, episodes, env=scenes.env_like(run, **overrides))
            rows.append({"policy": label, "arm": arm, "run": str(run.directory), "success_rate": res["success_rate"],
                         "collision_rate": res["collision_rate"], "timeouts": res["failures"]["timeouts"],
                         "episodes": res["episodes"]})
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """The 2x2 (policy x arm) success table, collisions beside each figure."""
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    arms = list(dict.fromkeys(r["arm"] for r in rows))
    by = {(r["policy"], r["arm"]): r for r in rows}
    lines = [f"{'success (collisions)':22s}" + "".join(f"{a:>20s}" for a in arms)]
    for p in policies:
        cells = [f"{by[p, a]['success_rate']:.1%} ({by[p, a]['collision_rate']:.1%})" for a in arms]
        lines.append(f"{p:22s}" + "".join(f"{c:>20s}" for c in cells))
    return "\n".join(lines)


# ------------------------------------------------------------------ pipeline
@dataclasses.dataclass(frozen=True)
class AdaptConfig:
    record_episodes: int = 32
    max_latency: int = 3
    fit: tuple[str, ...] = DEFAULT_FIT
    steps: float | None = None  # fine-tune env steps; None: `finetune_steps` of the run's
    spread: float = 0.1
    latency_spread: int = 0
    # the learning rate falls to zero over the fine-tune, so the policy
    # settles on the new arm by its end instead of still moving at full rate
    anneal_lr: bool = True
    eval_episodes: int = 1000
    run_name: str | None = None
    extra: tuple[str, ...] = ()


# a fine-tune's first updates (the critic still values the trained arm) cost
# success that takes ~200 PPO iterations to win back, twice a short run's
# (arm_reach) length; capped to keep a long run's fine-tune to CPU minutes
# (10M steps: arm_reach_obstacles' rate on 2 cores, about 75 s)
FINETUNE_RUN_FRACTION, FINETUNE_MAX_STEPS = 2.0, 10e6


def finetune_steps(run_steps: float) -> float:
    """The default fine-tune length for a run trained `run_steps` env steps."""
    return min(FINETUNE_RUN_FRACTION * float(run_steps), FINETUNE_MAX_STEPS)


def adapt(run_dir: Path, mismatch: Mismatch, config: AdaptConfig = AdaptConfig()) -> dict[str, Any]:
    """Record → identify → fine-tune → evaluate; writes adapt.json (and the
    recorded traces) into the fine-tuned run's directory and returns its content."""
    run_dir = Path(run_dir)
    run = load_run(run_dir)
    traces = record(run, mismatch, config.record_episodes)
    estimate, residual = identify(traces, run.env.model, ctrl_dt=run.config.env.ctrl_dt,
                                  max_latency=config.max_latency, fit=config.fit)
    ticks = sum(len(t.stamp) for t in traces)
    print(f"recorded {len(traces)} episodes ({ticks:,} servo ticks) on {describe(mismatch)}")
    print(f"identified {describe(estimate)} (residual {residual:.2e})")
    steps = config.steps or finetune_steps(run.config.ppo.total_env_steps)
    overrides = finetune_overrides(run_dir, estimate, steps=steps, fit=config.fit, spread=config.spread,
                                   latency_spread=config.latency_spread, run_name=config.run_name,
                                   extra=(f"ppo.anneal_lr={_hydra_value(config.anneal_lr)}", *config.extra))
    print("fine-tune: " + shlex.join(["python", "train.py", *overrides]))
    new_dir = finetune(compose(overrides))
    rows = evaluate({"before": run, "after": load_run(new_dir)}, mismatch, config.eval_episodes)
    print(table(rows))
    (new_dir / "adapt_traces").mkdir(exist_ok=True)
    for i, t in enumerate(traces):
        t.save(new_dir / "adapt_traces" / f"episode_{i:03d}.npz")
    doc = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "source_run": str(run_dir), "run": str(new_dir), "mismatch": dataclasses.asdict(mismatch),
           "estimate": dataclasses.asdict(estimate), "residual": residual, "fine_tune_steps": steps,
           "fine_tune_overrides": overrides, "config": dataclasses.asdict(config), "rows": rows}
    (new_dir / "adapt.json").write_text(json.dumps(doc, indent=2) + "\n")
    return doc


# ---------------------------------------------------------------- command line
def mismatch_argument(text: str) -> Mismatch:
    # argparse replaces a type function's ValueError with a message of its own
    try:
        return parse_mismatch(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The `deploy adapt` arguments, on `p` (a subparser, or a parser of its own)."""
    d = AdaptConfig()
    p.add_argument("run_dir", type=Path)
    p.add_argument("--mismatch", type=mismatch_argument, default=Mismatch(mass_scale=1.3, latency=2),
                   help=f"the simulated arm, key=value,...; keys: {', '.join(MISMATCH_KEYS)} "
                        "(default: mass_scale=1.3,latency=2)")
    p.add_argument("--record-episodes", type=int, default=d.record_episodes)
    p.add_argument("--max-latency", type=int, default=d.max_latency, help="policy steps searched")
    p.add_argument("--fit", nargs="+", default=list(d.fit), choices=SCALES, help="scales identified")
    p.add_argument("--steps", type=float, default=d.steps,
                   help=f"fine-tune env steps (default: {FINETUNE_RUN_FRACTION:g}x the run's, at most "
                        f"{FINETUNE_MAX_STEPS:.3g})")
    p.add_argument("--no-anneal-lr", dest="anneal_lr", action="store_false",
                   help="keep the run's learning rate schedule (default: annealed to zero)")
    p.add_argument("--spread", type=float, default=d.spread, help="scales drawn in estimate x [1-s, 1+s]")
    p.add_argument("--latency-spread", type=int, default=d.latency_spread, help="delay drawn in [L-k, L+k]")
    p.add_argument("--episodes", type=int, default=d.eval_episodes, help="held-out scenes per cell")
    p.add_argument("--run-name", default=None, help="the fine-tuned run's name (default: <run>-adapt-<time>)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="further fine-tune overrides")
    return p


def adapt_cli(argv: Sequence[str] | None = None) -> int:
    """`python -m armjax deploy adapt ...` as its own command: 0 done, 2 bad input."""
    p = add_arguments(argparse.ArgumentParser(prog="python -m armjax deploy adapt", description=__doc__,
                                              formatter_class=argparse.RawDescriptionHelpFormatter))
    return run_cli(p.parse_args(argv))


def run_cli(args: argparse.Namespace) -> int:
    """Runs parsed `add_arguments` arguments; one error line for bad input."""
    config = AdaptConfig(record_episodes=args.record_episodes, max_latency=args.max_latency, fit=tuple(args.fit),
                         steps=args.steps, spread=args.spread, anneal_lr=args.anneal_lr,
                         latency_spread=args.latency_spread, eval_episodes=args.episodes,
                         run_name=args.run_name, extra=tuple(args.set))
    try:
        adapt(args.run_dir, args.mismatch, config)
    except (FileNotFoundError, FileExistsError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(adapt_cli())
