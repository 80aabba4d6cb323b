"""Command shaping: from policy targets (50 Hz) to servo setpoints (500 Hz).

The env holds each policy target for the whole policy step (`NoShaping`), and
its stiff servos chase the step: the arm sees a step in position every 20 ms,
i.e. spikes of acceleration and jerk. On the robot side a shaper sits between
the policy and the servos; every shaper has the same small interface:

    shaper.reset(q)          # at rest at q
    shaper.set_target(q)     # a new policy target (once a policy step)
    q_cmd = shaper.next()    # the setpoint for the next servo tick

`RuckigShaper` plans a jerk-limited trajectory (Ruckig) from the shaper's
current position, velocity and acceleration through each new target at the
target stream's speed;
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
from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError

SHAPERS = ("ruckig", "exponential", "none")
_WORKING, _FINISHED = Result.Working, Result.Finished  # read once: a pybind11 enum's attribute costs a lookup


class Shaper(Protocol):
    def reset(self, q: np.ndarray) -> None: ...

    def set_target(self, q: np.ndarray) -> None: ...

    def next(self) -> np.ndarray: ...


def _vector(x, n: int, what: str) -> np.ndarray:
    x = np.asarray(x, np.float64)
    # a finite sum says every value is finite in one cheap call; only an
    # overflowing one needs the element-wise test
    if x.shape != (n,) or not (math.isfinite(x.sum()) or np.isfinite(x).all()):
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
    when a new target cuts a trajectory short. `next` only samples the
    planned trajectory one servo period further.

    `follow` True: each target is a point to pass through, `arrival` x the
    policy period after it arrives, at the target stream's velocity ((new − previous target) / period,
    clipped to `max_velocity`), with the segment stretched to span the period
    (Ruckig's `minimum_duration`), then on at that velocity until the next
    target. A stream at constant speed is then tracked at that speed,
    `arrival` x period behind, instead of stopping at every target.
    The period is the servo ticks between two `set_target` calls; the first
    target after `reset` (no period yet) is planned as a stop. If no new
    target comes by the end of a segment, the shaper brakes and comes back
    to the last target (an overshoot of at most the braking distance from
    the target's speed), so a stream that ends still ends at rest on its last
    target. `follow` False: every target is a place to stop (zero velocity
    there)."""

    def __init__(self, nu: int, servo_dt: float, max_velocity: float | Sequence[float],
                 max_acceleration: float | Sequence[float], max_jerk: float | Sequence[float],
                 follow: bool = True, arrival: float = 1.0):
        if not (math.isfinite(servo_dt) and servo_dt > 0):
            raise ValueError(f"servo_dt={servo_dt!r} must be > 0")
        if not (math.isfinite(arrival) and 0 < arrival <= 1):
            raise ValueError(f"arrival={arrival!r}: need 0 < arrival <= 1 (a share of the policy period)")
        self.nu, self.servo_dt, self.follow, self.arrival = nu, float(servo_dt), bool(follow), float(arrival)
        self.max_velocity = _limits(max_velocity, nu, "max_velocity")
        self.max_acceleration = _limits(max_acceleration, nu, "max_acceleration")
        self.max_jerk = _limits(max_jerk, nu, "max_jerk")
        self._low_velocity = -self.max_velocity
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
        self._in.minimum_duration = None
        self._otg.reset()
        self._pending = None
        self._hold, self._finished = q, True
        self._target = q.copy()
        self._ticks = 0  # servo ticks since the last target: 0, no period known yet
        self._period = 0  # servo ticks between the last two targets

    def set_target(self, q: np.ndarray) -> None:
        q = _vector(q, self.nu, "target")
        period = self._ticks * self.servo_dt
        if self.follow and period > 0:
            # np.clip's arithmetic (maximum, then minimum) without its wrapper's cost
            velocity = np.minimum(np.maximum((q - self._target) / period, self._low_velocity), self.max_velocity)
            self._plan(q, velocity, self.arrival * period)
        else:
            self._plan(q, np.zeros(self.nu), None)
        self._target, self._period, self._ticks = q, self._ticks, 0
        self._pending = self._update()

    def next(self) -> np.ndarray:
        self._ticks += 1
        if self._pending is not None:
            q, self._pending = self._pending, None
            return q
        if self._finished:
            if not any(self._in.target_velocity):
                return self._hold.copy()
            if self._ticks <= self._period:  # through the target early: on at its speed until the next
                return self._coast()
            self._plan(self._target, np.zeros(self.nu), None)  # the stream stopped: brake, back to its last target
        return self._update()

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last setpoint's (position, velocity, acceleration)."""
        i = self._in
        return np.array(i.current_position), np.array(i.current_velocity), np.array(i.current_acceleration)

    def _coast(self) -> np.ndarray:
        i = self._in
        q = np.array(i.current_position) + self.servo_dt * np.array(i.current_velocity)
        i.current_position, i.current_acceleration = q.tolist(), [0.0] * self.nu
        return q

    def _plan(self, position: np.ndarray, velocity: np.ndarray, duration: float | None) -> None:
        self._in.target_position, self._in.target_velocity = position.tolist(), velocity.tolist()
        self._in.minimum_duration = duration

    def _update(self) -> np.ndarray:
        result = self._solve()
        self._out.pass_to_input(self._in)
        self._finished = result == _FINISHED
        q = np.array(self._out.new_position)
        if self._finished:
            self._hold = q
        return q

    def _solve(self) -> Result:
        """One Ruckig step. Ruckig's time synchronisation fails now and then on
        a pass-through state with a set duration; the plan is then relaxed,
        first to the time-optimal pass, then to a stop at the target, so a
        numerical corner never costs the arm its setpoint stream."""
        relaxations = None  # built at the first failure: the common case pays nothing for them
        while True:
            try:
                result, why = self._otg.update(self._in, self._out), None
            except RuckigError as err:
                result, why = Result.Error, str(err).strip().splitlines()[0]
            if result == _WORKING or result == _FINISHED:
                return result
            if relaxations is None:
                relaxations = [lambda: setattr(self._in, "minimum_duration", None),
                               lambda: setattr(self._in, "target_velocity", [0.0] * self.nu)]
            if not relaxations:
                raise RuntimeError(f"ruckig could not plan to {self._in.target_position}: {why or result}")
            relaxations.pop(0)()


@dataclasses.dataclass(frozen=True)
class ShapingConfig:
    """Which shaper, and its limits. `max_velocity` None: the env's
    `velocity_limits` x `velocity_margin`.

    The Ruckig defaults are sized to the policy's largest demands, at the
    env's timing (a step of up to velocity_limit x ctrl_dt = 0.063 rad per
    20 ms period, 3.14 rad/s): each target is passed half a period after it
    arrives (`arrival` 0.5, a 10 ms lag: about what the exponential filter
    adds, which the policy, trained on the bare servo, tolerates; passing at
    the period's end, 20 ms, cost it 2-3 points); a full reversal of speed
    (2 x 3.14 rad/s) within that half period needs ~640 rad/s²; the jerk
    ramps that acceleration within a fifth of the period (640 / 0.004 s =
    1.6e5 rad/s³); and the velocity limit sits 20 % above the policy's so the
    shaper, once behind, catches up. On 400 held-out arm_reach episodes
    through the controller that keeps success within 1 point of unshaped
    (97.75 % against 98.5 %, the exponential filter's 97.75 %) and cuts
    peak jerk ~100x commanded (1.6e5 against 1.6e7 rad/s³) and ~20x
    measured (5e4 against 1e6); halving the acceleration and jerk lost
    another point, doubling them gained nothing. On hardware, lower them to
    the arm's rated joint limits where those are smaller. `alpha` 0.2: a
    time constant of ~9 ms, half a policy step."""

    kind: str = "ruckig"  # ruckig | exponential | none
    max_velocity: tuple[float, ...] | None = None  # rad/s, per joint; None: velocity_limits x velocity_margin
    velocity_margin: float = 1.2  # the env's velocity_limits' share the shaper may use (> 1: room to catch up)
    max_acceleration: float = 640.0  # rad/s², every joint
    max_jerk: float = 1.6e5  # rad/s³, every joint
    alpha: float = 0.2  # exponential: the share of the remaining gap closed a servo tick
    follow: bool = True  # ruckig: pass through the targets at the stream's speed (False: stop at each)
    arrival: float = 0.5  # ruckig, follow: the share of the policy period by which each target is passed

    def __post_init__(self):
        if self.kind not in SHAPERS:
            raise ValueError(f"shaping kind={self.kind!r}; choose one of {SHAPERS}")
        for name in ("max_acceleration", "max_jerk", "velocity_margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"shaping {name}={v!r} must be a finite number > 0")
        if not (isinstance(self.alpha, (int, float)) and 0 < self.alpha <= 1):
            raise ValueError(f"shaping alpha={self.alpha!r}: need 0 < alpha <= 1 (1: no filtering)")
        if not (isinstance(self.arrival, (int, float)) and 0 < self.arrival <= 1):
            raise ValueError(f"shaping arrival={self.arrival!r}: need 0 < arrival <= 1 (a share of the policy period)")
        if self.max_velocity is not None:
            v = np.asarray(self.max_velocity, np.float64)
            if v.ndim != 1 or not (np.isfinite(v).all() and (v > 0).all()):
                raise ValueError(f"shaping max_velocity={self.max_velocity!r}: need one value > 0 per joint, "
                                 "or None (the env's velocity_limits x velocity_margin)")


def make_shaper(config: ShapingConfig, velocity_limits: Sequence[float], servo_dt: float) -> Shaper:
    """The shaper `config` names for an arm whose env has `velocity_limits`
    (`env.velocity_limits`, one per joint)."""
    nu = len(velocity_limits)
    if config.kind == "none":
        return NoShaping(nu)
    if config.kind == "exponential":
        return ExponentialFilter(nu, config.alpha)
    vmax = (tuple(config.velocity_margin * np.asarray(velocity_limits, np.float64)) if config.max_velocity is None
            else config.max_velocity)
    if len(vmax) != nu:
        raise ValueError(f"shaping max_velocity has {len(vmax)} entries, the arm has {nu} joints")
    return RuckigShaper(nu, servo_dt, vmax, config.max_acceleration, config.max_jerk, config.follow,
                        config.arrival)
