"""Smoothing and timing of planned joint paths: a SciPy B-spline, re-checked, timed by TOPP-RA.

    path, smoothed = smooth(checker, waypoints)     # the spline, or the polyline where it cuts the margin
    traj = timed(env, plan)                         # q, q', q'' every control period (toppra)
    actions = to_actions(env, traj)                 # the env's joint-target increments per step

The spline is the one the hand-written `rrt.bspline` evaluates: a clamped
uniform cubic B-spline whose control points are the shortcut polyline
densified, so the curve stays near the (clear) polyline; SciPy's `BSpline`
evaluates it. The curve's samples, densified to the checker's resolution,
are checked like any edge; where a looser spline cuts into the margin,
tighter control points follow the polyline closer, and where every one
fails the polyline stands (`smoothed` False).

TOPP-RA (`toppra`) then finds the fastest timing of that geometric path
under per-joint velocity and acceleration limits, starting and ending at
rest. A smoothed path is timed as one C² curve through its checked samples;
a polyline segment by segment (each straight, so the arm stops at the
corners, where a curve through them would leave the checked lines).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
import toppra
import toppra.algorithm as toppra_algorithm
import toppra.constraint as toppra_constraint
from scipy.interpolate import BSpline, make_interp_spline

from armjax.envs.base import Env
from armjax.planning.rrt import Checker, Plan, densify

# a point this close to the previous one adds no path (rad)
_SAME = 1e-9


@dataclasses.dataclass(frozen=True)
class SplineConfig:
    # rad: the longest gap between control points along the polyline, loosest
    # first; tighter ones hug the polyline closer where a looser curve cuts
    # into the margin (rrt.py's PlannerConfig.step, step/2, step/4)
    spacings: tuple[float, ...] = (0.3, 0.15, 0.075)
    samples: int = 200  # curve samples, densified to the checker's resolution for the check
    degree: int = 3  # cubic: continuous acceleration along the path

    def __post_init__(self) -> None:
        if not self.spacings or any(s <= 0 for s in self.spacings):
            raise ValueError(f"spacings={self.spacings}: need at least one, each > 0")
        if self.samples < 2:
            raise ValueError(f"samples={self.samples}: must be >= 2")
        if not 1 <= self.degree <= 5:
            raise ValueError(f"degree={self.degree}: must be in 1..5")


@dataclasses.dataclass(frozen=True)
class TimingConfig:
    # fraction of env.config.velocity_limits: benchmarks/planner.py plays paths
    # at half speed, where the arm trails its targets by less than the 2 cm
    # planning margin
    velocity_scale: float = 0.5
    # rad/s², every joint: half-speed limits (1.3-1.6 rad/s) are reached in
    # about 0.4 s (20 control steps), a ramp the position servos follow; a
    # choice for the simulated arm, not a datasheet figure
    acceleration: float = 4.0
    grid_step: float = 0.02  # rad of path between TOPP-RA's gridpoints (the checker's resolution)

    def __post_init__(self) -> None:
        if not 0 < self.velocity_scale <= 1:
            raise ValueError(f"velocity_scale={self.velocity_scale}: must be in (0, 1]")
        for name in ("acceleration", "grid_step"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}={getattr(self, name)}: must be > 0")


class Trajectory(NamedTuple):
    t: np.ndarray  # (T,) s: 0, dt, 2 dt, ...; the last sample is the goal, at rest
    q: np.ndarray  # (T, nq) joint positions: the joint targets of consecutive control steps
    qd: np.ndarray  # (T, nq) rad/s
    qdd: np.ndarray  # (T, nq) rad/s²
    dt: float  # s, the control period
    duration: float  # s, TOPP-RA's time from start to goal (≤ t[-1] < duration + dt)


def clamped_spline(control: np.ndarray, degree: int = 3) -> BSpline:
    """The clamped uniform B-spline over `control` (K, nq) on [0, 1]: it starts and
    ends at the first and last control points; degree drops where K is too few."""
    k = min(degree, len(control) - 1)
    inner = np.linspace(0.0, 1.0, len(control) - k + 1)
    knots = np.concatenate([np.zeros(k), inner, np.ones(k)])
    return BSpline(knots, np.asarray(control, np.float64), k)


def _distinct(points: np.ndarray) -> np.ndarray:
    """The points without consecutive repeats (a spline through them needs a rising parameter)."""
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > _SAME])
    return points[keep]


def smooth(checker: Checker, waypoints: np.ndarray, config: SplineConfig = SplineConfig()) -> tuple[np.ndarray, bool]:
    """The dense checked path along a spline over `waypoints` (K, nq), and whether it
    is the spline (True) or the densified polyline, where every spline cut the margin."""
    resolution = checker.config.resolution
    polyline = densify(waypoints, resolution)
    if len(_distinct(waypoints)) < 3:
        return polyline, False  # a straight segment: nothing to smooth
    u = np.linspace(0.0, 1.0, config.samples)
    for spacing in config.spacings:
        curve = clamped_spline(densify(waypoints, spacing), config.degree)(u)
        dense = densify(curve, resolution)
        if checker.free(dense).all():
            return dense, True
    return polyline, False


def _chord(points: np.ndarray) -> np.ndarray:
    """Cumulative distance along the points, from 0."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def curves(plan: Plan) -> list[BSpline]:
    """The geometric path of a found plan as pieces parametrised by length (rad): one
    C² cubic through the checked samples of a smoothed path (they lie on a smooth
    curve, at most the checker's resolution apart), else each straight segment of
    the polyline on its own."""
    if plan.smoothed:
        points = _distinct(plan.path)
        if len(points) >= 4:
            return [make_interp_spline(_chord(points), points, k=3)]
    points = _distinct(plan.waypoints if len(plan.waypoints) else plan.path)
    return [make_interp_spline([0.0, np.linalg.norm(b - a)], np.stack([a, b]), k=1)
            for a, b in zip(points[:-1], points[1:])]


class _Path(toppra.interpolator.AbstractGeometricPath):
    """A SciPy spline as TOPP-RA's geometric path: positions and derivatives in its parameter."""

    def __init__(self, curve: BSpline):
        self.curve = curve

    def __call__(self, path_positions, order: int = 0) -> np.ndarray:
        return self.curve(path_positions, nu=order)

    @property
    def dof(self) -> int:
        return self.curve.c.shape[1]

    @property
    def path_interval(self) -> np.ndarray:
        k = self.curve.k
        return np.array([self.curve.t[k], self.curve.t[-k - 1]])

    @property
    def waypoints(self) -> tuple[np.ndarray, np.ndarray]:
        return self.curve.t, self.curve.c


def time_piece(curve: BSpline, velocity: np.ndarray, acceleration: np.ndarray,
               grid_step: float) -> toppra.ParametrizeConstAccel:
    """TOPP-RA's fastest rest-to-rest timing of one piece under |q'| ≤ velocity and
    |q''| ≤ acceleration (per joint); the constant-acceleration parametrisation, exact
    between its gridpoints (a spline fit through them could overshoot the limits)."""
    path = _Path(curve)
    lo, hi = path.path_interval
    grid = np.linspace(lo, hi, max(8, int(math.ceil((hi - lo) / grid_step)) + 1))
    limits = [toppra_constraint.JointVelocityConstraint(np.stack([-velocity, velocity], 1)),
              toppra_constraint.JointAccelerationConstraint(np.stack([-acceleration, acceleration], 1))]
    instance = toppra_algorithm.TOPPRA(limits, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    timed_piece = instance.compute_trajectory(0.0, 0.0)
    if timed_piece is None:  # rest-to-rest under box limits is always feasible; a bad path is not
        raise RuntimeError(f"TOPP-RA found no timing: {instance.problem_data.return_code}")
    return timed_piece


def _sample(pieces: list[toppra.ParametrizeConstAccel], dt: float) -> tuple[np.ndarray, ...]:
    """t, q, q', q'' every dt over the pieces played one after the other."""
    starts = np.concatenate([[0.0], np.cumsum([p.duration for p in pieces])])
    duration = float(starts[-1])
    t = np.arange(int(math.ceil(duration / dt - 1e-9)) + 1) * dt
    which = np.clip(np.searchsorted(starts, np.minimum(t, duration), side="right") - 1, 0, len(pieces) - 1)
    out = [np.zeros((len(t), pieces[0].dof)) for _ in range(3)]
    for i, piece in enumerate(pieces):
        sel = which == i
        local = np.clip(np.minimum(t[sel], duration) - starts[i], 0.0, piece.duration)
        for order in range(3):
            out[order][sel] = piece(local, order)
    # past the end (the last step's remainder) the arm holds the goal at rest
    after = t >= duration
    out[0][after] = pieces[-1](np.array([pieces[-1].duration]))[0]
    out[1][after] = out[2][after] = 0.0
    return t, *out


def time_optimal(pieces: list[BSpline], velocity: np.ndarray, acceleration: np.ndarray, dt: float,
                 grid_step: float = TimingConfig.grid_step) -> Trajectory:
    """The pieces timed one after the other (each from rest to rest), sampled every `dt`."""
    if not pieces:
        raise ValueError("no path to time: the plan has no pieces")
    velocity, acceleration = (np.asarray(x, np.float64) for x in (velocity, acceleration))
    timed_pieces = [time_piece(c, velocity, acceleration, grid_step) for c in pieces]
    t, q, qd, qdd = _sample(timed_pieces, dt)
    return Trajectory(t, q, qd, qdd, dt, float(sum(p.duration for p in timed_pieces)))


def timed(env: Env, plan: Plan, config: TimingConfig = TimingConfig()) -> Trajectory:
    """A found plan's time-optimal trajectory under the env's velocity limits (× the
    config's scale) and the config's acceleration, sampled every control period."""
    if not plan.found:
        raise ValueError("the plan found no path: there is nothing to time")
    velocity = np.asarray(env.config.velocity_limits, np.float64) * config.velocity_scale
    acceleration = np.full(len(velocity), config.acceleration)
    pieces = curves(plan)
    if not pieces:  # start and goal coincide: hold still
        q = plan.path[:1]
        return Trajectory(np.zeros(1), q, np.zeros_like(q), np.zeros_like(q), env.config.ctrl_dt, 0.0)
    return time_optimal(pieces, velocity, acceleration, env.config.ctrl_dt, config.grid_step)


def to_actions(env: Env, trajectory: Trajectory) -> np.ndarray:
    """(T - 1, nq) actions in [-1, 1] that move the env's joint targets through the
    trajectory's positions, one sample per control step (the first is the start)."""
    step = np.asarray(env.config.velocity_limits, np.float64) * env.config.ctrl_dt
    return np.clip(np.diff(trajectory.q, axis=0) / step, -1.0, 1.0)
