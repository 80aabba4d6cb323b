"""Command shaping: from policy targets (50 Hz) to servo setpoints (500 Hz).

The env holds each policy target for the whole policy step (`NoShaping`), and
its stiff servos chase the step: the arm sees a step in position every 20 ms,
i.e. spikes of acceleration and jerk. On the robot side a shaper sits between
the policy and the servos; every shaper has the same small interface:

    shaper.reset(q)          # at rest at q
    shaper.set_target(q)     # a new policy target (once a policy step)
    q_cmd = shaper.next()    # the setpoint for the next servo tick

`RuckigShaper` plans a time-optimal jerk-limited trajectory (Ruckig) from the
shaper's current position, velocity and acceleration to each new target;
`ExponentialFilter` is a first-order low-pass (cheap, but neither velocity
nor jerk is bounded). `ShapingConfig` picks one, with limits derived from the
env's velocity limits; `make_shaper` builds it.

Only NumPy, Ruckig and the standard library: the robot side runs without JAX.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np
from ruckig import InputParameter, OutputParameter, Result, Ruckig

SHAPERS = ("ruckig", "exponential", "none")


class Shaper(Protocol):
    def reset(self, q: np.ndarray) -> None: ...

    def set_target(self, q: np.ndarray) -> None: ...

    def next(self) -> np.ndarray: ...


def _vector(x, n: int, what: str) -> np.ndarray:
    x = np.asarray(x, np.float64)
    if x.shape != (n,) or not np.isfinite(x).all():
        raise ValueError(f"{what} must be {n} finite values, got shape {x.shape}: {x}")
    return x.copy()


def _limits(x: float | Sequence[float], n: int, what: str) -> np.ndarray:
    """A per-joint limit: one value for every joint or one per joint; > 0."""
    v = np.broadcast_to(np.asarray(x, np.float64), (n,)) if np.ndim(x) == 0 else np.asarray(x, np.float64)
    if v.shape != (n,) or not (np.isfinite(v).all() and (v > 0).all()):
        raise ValueError(f"{what}={x!r}: need one value or {n} (one per joint), each finite and > 0")
    return v.copy()


class NoShaping:
    """The target held for the whole policy step: what the env does."""

    def __init__(self, nu: int):
        self.nu = nu
        self._q = np.zeros(nu)

    def reset(self, q: np.ndarray) -> None:
        self._q = _vector(q, self.nu, "q")

    def set_target(self, q: np.ndarray) -> None:
        self._q = _vector(q, self.nu, "target")

    def next(self) -> np.ndarray:
        return self._q.copy()


class ExponentialFilter:
    """First-order low-pass at the servo rate: q ← q + alpha·(target − q) a
    tick. alpha = 1 is `NoShaping`; the time constant is about
    servo_dt / alpha (alpha 0.1 at 2 ms: 19 ms, one policy step)."""

    def __init__(self, nu: int, alpha: float):
        if not (math.isfinite(alpha) and 0 < alpha <= 1):
            raise ValueError(f"alpha={alpha!r}: need 0 < alpha <= 1 (1: no filtering)")
        self.nu, self.alpha = nu, float(alpha)
        self._q = np.zeros(nu)
        self._target = np.zeros(nu)

    def reset(self, q: np.ndarray) -> None:
        self._q = _vector(q, self.nu, "q")
        self._target = self._q.copy()

    def set_target(self, q: np.ndarray) -> None:
        self._target = _vector(q, self.nu, "target")

    def next(self) -> np.ndarray:
        self._q += self.alpha * (self._target - self._q)
        return self._q.copy()


class RuckigShaper:
    """Jerk-limited trajectories between policy targets (Ruckig, online).

    `set_target` plans from the shaper's own commanded (position, velocity,
    acceleration), so the setpoint stream stays continuous in acceleration
    when a new target cuts a trajectory short, to rest at the target (zero
    velocity there: a target the safety checker approved is a place to stop,
    not to pass through). Planning happens in `set_target`; `next` only
    samples the planned trajectory one servo period further."""

    def __init__(self, nu: int, servo_dt: float, max_velocity: float | Sequence[float],
                 max_acceleration: float | Sequence[float], max_jerk: float | Sequence[float]):
        if not (math.isfinite(servo_dt) and servo_dt > 0):
            raise ValueError(f"servo_dt={servo_dt!r} must be > 0")
        self.nu, self.servo_dt = nu, float(servo_dt)
        self.max_velocity = _limits(max_velocity, nu, "max_velocity")
        self.max_acceleration = _limits(max_acceleration, nu, "max_acceleration")
        self.max_jerk = _limits(max_jerk, nu, "max_jerk")
        self._otg = Ruckig(nu, self.servo_dt)
        self._in, self._out = InputParameter(nu), OutputParameter(nu)
        self._in.max_velocity = self.max_velocity.tolist()
        self._in.max_acceleration = self.max_acceleration.tolist()
        self._in.max_jerk = self.max_jerk.tolist()
        self._pending: np.ndarray | None = None
        self.reset(np.zeros(nu))

    def reset(self, q: np.ndarray) -> None:
        q = _vector(q, self.nu, "q")
        zero = [0.0] * self.nu
        self._in.current_position, self._in.current_velocity, self._in.current_acceleration = q.tolist(), zero, zero
        self._in.target_position, self._in.target_velocity, self._in.target_acceleration = q.tolist(), zero, zero
        self._otg.reset()
        self._pending = None
        self._hold, self._finished = q, True

    def set_target(self, q: np.ndarray) -> None:
        self._in.target_position = _vector(q, self.nu, "target").tolist()
        self._pending = self._update()

    def next(self) -> np.ndarray:
        if self._pending is not None:
            q, self._pending = self._pending, None
            return q
        if self._finished:
            return self._hold.copy()
        return self._update()

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last setpoint's (position, velocity, acceleration)."""
        i = self._in
        return np.array(i.current_position), np.array(i.current_velocity), np.array(i.current_acceleration)

    def _update(self) -> np.ndarray:
        result = self._otg.update(self._in, self._out)
        if result not in (Result.Working, Result.Finished):
            raise RuntimeError(f"ruckig could not plan to {self._in.target_position}: {result}")
        self._out.pass_to_input(self._in)
        self._finished = result == Result.Finished
        q = np.array(self._out.new_position)
        if self._finished:
            self._hold = q
        return q


@dataclasses.dataclass(frozen=True)
class ShapingConfig:
    """Which shaper, and its limits. `max_velocity` None: the env's
    `velocity_limits` (the policy's own per-step bound, so a full-speed policy
    is not slowed down).

    The acceleration and jerk defaults come from the env's timing: reach the
    top speed (3.14 rad/s) in about 1.5 policy steps (3.14 / 0.03 s ≈ 100
    rad/s²) with the acceleration ramped up within one (100 / 0.02 s = 5000
    rad/s³). Against the unshaped step (~1.6e4 rad/s² and ~1.6e7 rad/s³
    commanded, ~1e6 rad/s³ measured) that cuts the arm's peak jerk ~170x,
    while the shaped arm strays ~0.03 rad RMS from the unshaped one
    (`benchmarks/shaping.py`; 30 and 1000 give ~650x and 0.055 rad). On
    hardware, lower them to the arm's rated joint limits where those are
    smaller. `alpha` 0.2: a time constant of ~9 ms, half a policy step."""

    kind: str = "ruckig"  # ruckig | exponential | none
    max_velocity: tuple[float, ...] | None = None  # rad/s, per joint; None: the env's velocity_limits
    max_acceleration: float = 100.0  # rad/s², every joint
    max_jerk: float = 5000.0  # rad/s³, every joint
    alpha: float = 0.2  # exponential: the share of the remaining gap closed a servo tick

    def __post_init__(self):
        if self.kind not in SHAPERS:
            raise ValueError(f"shaping kind={self.kind!r}; choose one of {SHAPERS}")
        for name in ("max_acceleration", "max_jerk"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"shaping {name}={v!r} must be a finite number > 0")
        if not (isinstance(self.alpha, (int, float)) and 0 < self.alpha <= 1):
            raise ValueError(f"shaping alpha={self.alpha!r}: need 0 < alpha <= 1 (1: no filtering)")
        if self.max_velocity is not None:
            v = np.asarray(self.max_velocity, np.float64)
            if v.ndim != 1 or not (np.isfinite(v).all() and (v > 0).all()):
                raise ValueError(f"shaping max_velocity={self.max_velocity!r}: need one value > 0 per joint, "
                                 "or None (the env's velocity_limits)")


def make_shaper(config: ShapingConfig, velocity_limits: Sequence[float], servo_dt: float) -> Shaper:
    """The shaper `config` names for an arm whose env has `velocity_limits`
    (`env.config.velocity_limits`, one per joint)."""
    nu = len(velocity_limits)
    if config.kind == "none":
        return NoShaping(nu)
    if config.kind == "exponential":
        return ExponentialFilter(nu, config.alpha)
    vmax = velocity_limits if config.max_velocity is None else config.max_velocity
    if len(vmax) != nu:
        raise ValueError(f"shaping max_velocity has {len(vmax)} entries, the arm has {nu} joints")
    return RuckigShaper(nu, servo_dt, vmax, config.max_acceleration, config.max_jerk)
