"""Smoothing and timing of planned joint paths: a SciPy B-spline, re-checked, timed by TOPP-RA.

    smoothed = smooth(checker, waypoints)       # the spline, or the polyline where it cuts the margin
    traj = timed(env, smoothed)                 # q, q', q'' every control period (toppra)
    actions = to_actions(env, traj)             # the env's joint-target increments per step

The spline is a clamped uniform cubic B-spline whose control points are
the shortcut polyline densified, so the curve stays near the (clear)
polyline; SciPy's `BSpline` evaluates it. The curve's samples, densified to the checker's resolution,
are checked like any edge; where a looser spline cuts into the margin,
tighter control points follow the polyline closer, and where every one
fails the polyline stands (`smoothed` False).

TOPP-RA (`toppra`) then finds the fastest timing of that geometric path
under per-joint velocity and acceleration limits, starting and ending at
rest: the spline itself (C², its derivatives exact), or a polyline segment
by segment (each straight, so the arm stops at the corners, where a curve
through them would leave the checked lines).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import toppra
import toppra.algorithm as toppra_algorithm
import toppra.constraint as toppra_constraint
from scipy.interpolate import BSpline, make_interp_spline

from armjax.envs.base import Env
from armjax.planning.checker import Checker, densify
from armjax.planning.config import SplineConfig, TimingConfig

# a point this close to the previous one adds no path (rad)
_SAME = 1e-9


class Trajectory(NamedTuple):
    t: np.ndarray  # (T,) s: 0, dt, 2 dt, ...; the last sample is the goal, at rest
    q: np.ndarray  # (T, nq) joint positions: the joint targets of consecutive control steps
    qd: np.ndarray  # (T, nq) rad/s
    qdd: np.ndarray  # (T, nq) rad/s²
    dt: float  # s, the control period
    duration: float  # s from start to goal (≤ t[-1] < duration + dt)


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


def _chord(points: np.ndarray) -> np.ndarray:
    """Cumulative distance along the points, from 0."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


class Smoothed(NamedTuple):
    path: np.ndarray  # (M, nq) the checked configurations, at most the checker's resolution apart
    smoothed: bool  # the spline; False: the densified polyline (every spline cut the margin)
    pieces: list[BSpline]  # the geometric path to time: the spline, else each straight segment


def _segments(points: np.ndarray) -> list[BSpline]:
    """Each straight segment between consecutive distinct points, as a degree-1 spline."""
    points = _distinct(points)
    return [make_interp_spline([0.0, 1.0], np.stack([a, b]), k=1) for a, b in zip(points[:-1], points[1:])]


def smooth(checker: Checker, waypoints: np.ndarray, config: SplineConfig = SplineConfig()) -> Smoothed:
    """A spline over `waypoints` (K, nq) whose samples, densified to the checker's
    resolution, keep the margin; the polyline where every spline tried cuts it.

    The check covers the chords between consecutive curve samples (about 0.015 rad
    apart on a 3 rad path), which the cubic leaves by far less than a millimetre."""
    resolution = checker.config.resolution
    if len(_distinct(waypoints)) < 3:  # one straight segment: smooth as it is
        return Smoothed(densify(waypoints, resolution), True, _segments(waypoints))
    polyline = Smoothed(densify(waypoints, resolution), False, _segments(waypoints))
    u = np.linspace(0.0, 1.0, config.samples)
    for spacing in config.spacings:
        curve = clamped_spline(densify(waypoints, spacing), config.degree)
        dense = densify(curve(u), resolution)
        if checker.free(dense).all():
            return Smoothed(dense, True, [curve])
    return polyline


class _Path(toppra.interpolator.AbstractGeometricPath):
    """A SciPy spline as TOPP-RA's geometric path: positions and derivatives in its parameter."""

    def __init__(self, curve: BSpline):
        self.curve = curve

    def __call__(self, path_positions: float | np.ndarray, order: int = 0) -> np.ndarray:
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


def _gridpoints(path: _Path, step: float, samples: int = 512) -> np.ndarray:
    """Path parameters about `step` rad of path apart (the parameter's speed varies)."""
    lo, hi = path.path_interval
    u = np.linspace(lo, hi, samples)
    length = _chord(path(u))
    n = max(8, int(math.ceil(length[-1] / step)) + 1)
    grid = np.interp(np.linspace(0.0, length[-1], n), length, u)
    grid[0], grid[-1] = lo, hi
    return grid


def time_piece(curve: BSpline, velocity: np.ndarray, acceleration: np.ndarray,
               grid_step: float) -> toppra.ParametrizeConstAccel:
    """TOPP-RA's fastest rest-to-rest timing of one piece under |q'| ≤ velocity and
    |q''| ≤ acceleration (per joint); the constant-acceleration parametrisation, exact
    between its gridpoints (a spline fit through them could overshoot the limits)."""
    path = _Path(curve)
    grid = _gridpoints(path, grid_step)
    limits = [toppra_constraint.JointVelocityConstraint(np.stack([-velocity, velocity], 1)),
              toppra_constraint.JointAccelerationConstraint(np.stack([-acceleration, acceleration], 1))]
    instance = toppra_algorithm.TOPPRA(limits, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    timed_piece = instance.compute_trajectory(0.0, 0.0)
    if timed_piece is None:  # rest-to-rest under box limits is always feasible; a bad path is not
        raise RuntimeError(f"TOPP-RA found no timing: {instance.problem_data.return_code}")
    return timed_piece


def _evaluate(pieces: list[toppra.ParametrizeConstAccel], tau: np.ndarray) -> list[np.ndarray]:
    """q, q', q'' at the times `tau` of the pieces played one after the other; past the
    end the arm holds the goal at rest."""
    starts = np.concatenate([[0.0], np.cumsum([p.duration for p in pieces])])
    which = np.clip(np.searchsorted(starts, tau, side="right") - 1, 0, len(pieces) - 1)
    out = [np.zeros((len(tau), pieces[0].dof)) for _ in range(3)]
    for i, piece in enumerate(pieces):
        sel = which == i
        local = np.clip(tau[sel] - starts[i], 0.0, piece.duration)
        for order in range(3):
            out[order][sel] = piece(local, order)
    after = tau >= starts[-1]
    out[0][after] = pieces[-1](np.array([pieces[-1].duration]))[0]
    out[1][after] = out[2][after] = 0.0
    return out


def _slowdown(pieces: list[toppra.ParametrizeConstAccel], velocity: np.ndarray, acceleration: np.ndarray,
              step: float) -> float:
    """How much slower (≥ 1) the pieces must play to keep both limits everywhere.

    TOPP-RA holds them at its gridpoints; between them the path's curvature
    changes under a constant path acceleration, and near a rounded corner q''
    overshoots (by up to 85 % at a 0.02 rad grid, 6 % at 0.01). Played k times
    slower, velocities scale by 1/k and accelerations by 1/k², so the worst
    ratio on a fine time grid sets k."""
    duration = sum(p.duration for p in pieces)
    tau = np.linspace(0.0, duration, max(2, int(math.ceil(duration / step)) + 1))
    _, qd, qdd = _evaluate(pieces, tau)
    ratio_v = np.max(np.abs(qd) / velocity)
    ratio_a = np.max(np.abs(qdd) / acceleration)
    return float(max(1.0, ratio_v, math.sqrt(ratio_a)))


def time_optimal(pieces: list[BSpline], velocity: np.ndarray, acceleration: np.ndarray, dt: float,
                 grid_step: float = TimingConfig.grid_step) -> Trajectory:
    """The pieces timed one after the other (each from rest to rest) within the limits,
    sampled every `dt`."""
    if not pieces:
        raise ValueError("no path to time: the plan has no pieces")
    velocity, acceleration = (np.asarray(x, np.float64) for x in (velocity, acceleration))
    timed_pieces = [time_piece(c, velocity, acceleration, grid_step) for c in pieces]
    slow = _slowdown(timed_pieces, velocity, acceleration, dt / 8)
    duration = slow * sum(p.duration for p in timed_pieces)
    t = np.arange(int(math.ceil(duration / dt - 1e-9)) + 1) * dt
    q, qd, qdd = _evaluate(timed_pieces, np.minimum(t, duration) / slow)
    return Trajectory(t, q, qd / slow, qdd / slow**2, dt, duration)


def timed(env: Env, smoothed: Smoothed, config: TimingConfig = TimingConfig()) -> Trajectory:
    """The time-optimal trajectory along a smoothed path under the env's velocity
    limits (× the config's scale) and the config's acceleration, sampled every
    control period; where start and goal coincide, the one configuration at rest."""
    dt = env.config.ctrl_dt
    if not smoothed.pieces:
        q = smoothed.path[:1]
        return Trajectory(np.zeros(1), q, np.zeros_like(q), np.zeros_like(q), dt, 0.0)
    velocity = np.asarray(env.velocity_limits, np.float64) * config.velocity_scale
    acceleration = np.full(len(velocity), config.acceleration)
    return time_optimal(smoothed.pieces, velocity, acceleration, dt, config.grid_step)


def to_actions(env: Env, trajectory: Trajectory) -> np.ndarray:
    """(T - 1, nq) actions in [-1, 1] that move the env's joint targets through the
    trajectory's positions, one sample per control step (the first is the start)."""
    step = np.asarray(env.velocity_limits, np.float64) * env.config.ctrl_dt
    return np.clip(np.diff(trajectory.q, axis=0) / step, -1.0, 1.0)
