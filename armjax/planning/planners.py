"""Joint-space planning with OMPL's planners, the env's collision model as their check.

    plan = plan_path(env, state, OMPLConfig(planner="RRTConnect"))
    plan = plan_path(env, state, goals=ik_goals)   # any of several goal configurations

OMPL (PyPI `ompl`, its nanobind bindings) searches the joint box; every
configuration it asks about goes to the batched, jitted `checker.Checker` (the
env's capsule distances: obstacles and table by `margin`, the links among
themselves). A state is one call, and a motion one call too where OMPL's
own validator would call back once per state along it: a `MotionValidator`
subclass checks the straight edge every `resolution` rad, both ends
included, in batches of up to `motion_batch` configurations (a `range`-long
edge in one), coarse to fine. What a callback costs (benchmarks/planners.py,
2-core AMD EPYC): a per-state callback of NumPy alone runs 110,000 times a
second, one into the jitted check 8,000-17,000 (33 µs a call for 1
configuration, 167 µs for 64: XLA:CPU's per-call overhead dominates), so a
motion's batch checks 130,000 configurations a second. OMPL's path
simplifier then drops the vertices it can, checker.py's greedy shortcuts cut
the corners left, and `trajectory.smooth` fits its re-checked B-spline; it
all comes back as a `checker.Plan`.

Planning stops at the first solution (RRTConnect: the shortest of `runs`
seeded runs) or, for the optimizing planners, after `improve_motions`
motion checks more (a count, not a time, so that a fixed seed gives the
same plan); always within `time_limit`, after which it is
"no plan" (`found` False), as it is at once for an invalid start or where
no goal is clear.

The bindings print nanobind leak warnings at exit for OMPL objects still
alive then. Every object here lives inside one call and no callback holds
one (a cycle through C++ would outlive the call), so none is left at exit;
BIT*'s planner data leaks inside OMPL, so it is never asked for.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from armjax.envs.base import Env, State
from armjax.planning.checker import CheckConfig, Checker, Plan, densify, segment_batches, shortcut
from armjax.planning.config import PLANNER_NAMES, SIMPLIFY, OMPLConfig, SplineConfig, TimingConfig
from armjax.planning.trajectory import Smoothed, Trajectory, smooth, timed

# by name (config.PLANNER_NAMES, OMPLConfig's choices); each single-threaded
# (a callback from another thread would need the GIL there)
PLANNERS: dict[str, Callable[[ob.SpaceInformation], ob.Planner]] = {name: getattr(og, name) for name in PLANNER_NAMES}
# asymptotically optimal: they improve a first solution until told to stop
OPTIMIZING = frozenset({"RRTstar", "InformedRRTstar", "BITstar"})
_NEAR_STRAIGHT = 1.1  # × the straight line's length: a path this short ends the runs


@dataclasses.dataclass
class Checks:
    """What the validity callbacks cost: counts and the seconds spent inside them."""

    states: int = 0  # per-state callbacks (one configuration each)
    state_seconds: float = 0.0
    motions: int = 0  # motion callbacks (one batch of configurations each)
    motion_configurations: int = 0
    motion_seconds: float = 0.0

    @property
    def states_per_second(self) -> float:
        """Per-state callbacks per second spent in them."""
        return self.states / self.state_seconds if self.state_seconds else math.nan

    @property
    def configurations_per_second(self) -> float:
        """Configurations checked per second of callback, states and motions together."""
        seconds = self.state_seconds + self.motion_seconds
        return (self.states + self.motion_configurations) / seconds if seconds else math.nan

    def add(self, other: Checks) -> None:
        for f in dataclasses.fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))


class _Motions(ob.MotionValidator):
    """OMPL's motion check as one batched call: `check(a, b)` on the edge's end configurations."""

    def __init__(self, si: ob.SpaceInformation, check: Callable[[np.ndarray, np.ndarray], bool], n: int):
        super().__init__(si)
        # no reference to `si` here: it holds this validator, and a cycle through C++ would leak
        self._check = check
        self._n = n

    def checkMotion(self, a: ob.State, b: ob.State) -> bool:  # noqa: N802 (OMPL's name)
        return self._check(np.asarray(a[0 : self._n]), np.asarray(b[0 : self._n]))


def _state_check(checker: Checker, n: int, checks: Checks) -> Callable[[ob.State], bool]:
    def valid(s: ob.State) -> bool:
        t0 = time.perf_counter()
        ok = bool(checker.free(np.asarray(s[0:n])[None])[0])
        checks.states += 1
        checks.state_seconds += time.perf_counter() - t0
        return ok

    return valid


def _motion_check(checker: Checker, checks: Checks) -> Callable[[np.ndarray, np.ndarray], bool]:
    def motion(a: np.ndarray, b: np.ndarray) -> bool:
        t0 = time.perf_counter()
        ok = True
        for batch in segment_batches(a, b, checker.config.resolution, checker.chunk):
            checks.motion_configurations += len(batch)
            if not checker.free(batch).all():
                ok = False
                break
        checks.motions += 1
        checks.motion_seconds += time.perf_counter() - t0
        return ok

    return motion


def _space(lo: np.ndarray, hi: np.ndarray) -> ob.RealVectorStateSpace:
    space = ob.RealVectorStateSpace(len(lo))
    bounds = ob.RealVectorBounds(len(lo))
    for i, (a, b) in enumerate(zip(lo, hi)):
        bounds.setLow(i, float(a))
        bounds.setHigh(i, float(b))
    space.setBounds(bounds)
    return space


def _state(space: ob.RealVectorStateSpace, q: np.ndarray) -> ob.State:
    s = space.allocState()
    s[0 : len(q)] = [float(x) for x in q]
    return s


def _seed(seed: int) -> None:
    """OMPL's seed for the samplers allocated next. OMPL logs an error when a seed
    follows earlier sampling, yet the planners made afterwards draw the same
    sequence again (tests/test_planners.py), which is all a plan needs; the log
    is off meanwhile."""
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(seed)
    finally:
        ou.setLogLevel(level)


def _planner(si: ob.SpaceInformation, config: OMPLConfig) -> ob.Planner:
    planner = PLANNERS[config.planner](si)
    if hasattr(planner, "setRange"):
        planner.setRange(config.range)
    if hasattr(planner, "setSamplesPerBatch"):
        planner.setSamplesPerBatch(config.batch_samples)
    return planner


def _until(deadline: float, checks: Checks, motions: float = math.inf) -> ob.PlannerTerminationCondition:
    """Stop at the deadline (perf_counter seconds) or after `motions` motion checks in all."""
    return ob.PlannerTerminationCondition(lambda: time.perf_counter() >= deadline or checks.motions >= motions)


def _objective(si: ob.SpaceInformation) -> ob.PathLengthOptimizationObjective:
    """Joint-space path length, satisfied by any solution: an optimizing planner's
    first solve stops at its first path (the improving solve lowers the bar)."""
    objective = ob.PathLengthOptimizationObjective(si)
    objective.setCostThreshold(ob.Cost(math.inf))
    return objective


def _setup(checker: Checker, start: np.ndarray, goals: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           config: OMPLConfig, checks: Checks) -> og.SimpleSetup:
    """A SimpleSetup ready to solve: space, checks at `resolution`, start, goal states, planner."""
    n = len(start)
    space = _space(lo, hi)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(_state_check(checker, n, checks))
    si = setup.getSpaceInformation()
    # OMPL's own motion checks (none here but the simplifier's) at the same spacing
    si.setStateValidityCheckingResolution(config.resolution / space.getMaximumExtent())
    si.setMotionValidator(_Motions(si, _motion_check(checker, checks), n))
    setup.setStartState(_state(space, start))
    goal = ob.GoalStates(si)
    for g in goals:
        goal.addState(_state(space, g))
    setup.setGoal(goal)
    setup.setPlanner(_planner(si, config))
    setup.setOptimizationObjective(_objective(si))
    return setup


def _vertices(setup: og.SimpleSetup, n: int) -> list[np.ndarray] | None:
    """The configurations of the setup's exact solution path, None if it has none."""
    if not setup.haveExactSolutionPath():
        return None
    return [np.asarray(s[0:n]) for s in setup.getSolutionPath().getStates()]


def _simplify(setup: og.SimpleSetup, path: list[np.ndarray], how: str) -> list[np.ndarray]:
    """The path through OMPL's simplifier (its motion checks are ours): `how` in SIMPLIFY."""
    if how == "none":
        return path
    geometric = og.PathGeometric(setup.getSpaceInformation(), [_state(setup.getStateSpace(), q) for q in path])
    simplifier = setup.getPathSimplifier()
    if how == "reduce":
        simplifier.reduceVertices(geometric)
    else:
        simplifier.simplifyMax(geometric)
    return [np.asarray(s[0 : len(path[0])]) for s in geometric.getStates()]


def _length(path: list[np.ndarray]) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(path), axis=0), axis=1).sum())


def _improve(setup: og.SimpleSetup, first: list[np.ndarray], checks: Checks, motions: float,
             deadline: float) -> list[np.ndarray]:
    """A second solve of an optimizing planner on its kept tree, where no cost suffices,
    until `motions` motion checks in all: its path where shorter than `first`."""
    # OMPL ranks a solution that met the objective's bar (the first, any cost)
    # above every later one, so the first goes before the planner improves it
    setup.getProblemDefinition().clearSolutionPaths()
    setup.getOptimizationObjective().setCostThreshold(ob.Cost(0.0))
    setup.solve(_until(deadline, checks, motions))
    better = _vertices(setup, len(first[0]))
    return better if better is not None and _length(better) < _length(first) else first


def _clear_goals(checker: Checker, goals: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The goals (G, nq) inside the joint box that keep the margin."""
    goals = goals[np.all((goals >= lo) & (goals <= hi), axis=1)]
    return goals[checker.free(goals)] if len(goals) else goals


def _run(checker: Checker, start: np.ndarray, goals: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             config: OMPLConfig, checks: Checks, seed: int, deadline: float) -> list[np.ndarray] | None:
    """One planner run with its own seed until the deadline: its simplified path, or None."""
    _seed(seed)
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_WARN)  # OMPL's progress lines are INFO
    try:
        setup = _setup(checker, start, goals, lo, hi, config, checks)
        setup.solve(_until(deadline, checks))
        path = _vertices(setup, len(start))
        if path is not None and config.planner in OPTIMIZING and config.improve_motions:
            path = _improve(setup, path, checks, checks.motions + config.improve_motions, deadline)
        return None if path is None else _simplify(setup, path, config.simplify)
    finally:
        ou.setLogLevel(level)


def solve(checker: Checker, start: np.ndarray, goals: np.ndarray, lo: np.ndarray, hi: np.ndarray,
          config: OMPLConfig = OMPLConfig(), checks: Checks | None = None) -> list[np.ndarray] | None:
    """OMPL's path (its vertices, simplified; the shortest of `runs`) from
    `start` to one of `goals` (G, nq) in the box [lo, hi], or None: no clear goal, an
    invalid start, or nothing within the time limit."""
    checks = Checks() if checks is None else checks
    goals = _clear_goals(checker, np.atleast_2d(np.asarray(goals, np.float64)), lo, hi)
    if len(goals) == 0 or not checker.free(np.asarray(start)[None])[0]:
        return None
    checker.warm(len(start))
    deadline = time.perf_counter() + config.time_limit
    straight = np.linalg.norm(goals - start, axis=1).min()
    best = None
    for run in range(1 if config.planner in OPTIMIZING else config.runs):
        path = _run(checker, start, goals, lo, hi, config, checks, config.seed + run, deadline)
        if path is not None and (best is None or _length(path) < _length(best)):
            best = path
        # a run that found nothing had the whole time limit; a path within 10 %
        # of the straight line to the nearest goal leaves little to gain
        if best is None or time.perf_counter() >= deadline or _length(best) <= _NEAR_STRAIGHT * straight:
            break
    return best


def _scene(state: State, goals: np.ndarray | None) -> tuple[Any, np.ndarray, np.ndarray]:
    """The scene's obstacles, start (its commanded configuration) and goals (G, nq)."""
    start = np.asarray(state.physics.ctrl, np.float64)
    goals = state.info["goal_qpos"] if goals is None else goals
    return state.info.get("obstacles"), start, np.atleast_2d(np.asarray(goals, np.float64))


def _plan(env: Env, state: State, config: OMPLConfig, goals: np.ndarray | None, spline: SplineConfig,
          checks: Checks | None) -> tuple[Plan, Smoothed | None]:
    """plan_path's plan, and the smoothed path it came from (None without a plan)."""
    t0 = time.perf_counter()
    obstacles, start, goals = _scene(state, goals)
    checker = Checker(env, obstacles, CheckConfig(margin=config.margin, resolution=config.resolution),
                             config.motion_batch)
    lo, hi = np.asarray(env.joint_low, np.float64), np.asarray(env.joint_high, np.float64)
    counted = Checks()
    vertices = solve(checker, start, goals, lo, hi, config, counted)
    if checks is not None:
        checks.add(counted)
    if vertices is None:
        empty = np.zeros((0, len(start)))
        return Plan(False, empty, empty, counted.motions, counted.states, time.perf_counter() - t0, False), None
    waypoints = shortcut(checker, list(densify(np.asarray(vertices), config.shortcut_spacing)))
    smoothed = smooth(checker, waypoints, spline)
    plan = Plan(True, smoothed.path, waypoints, counted.motions, counted.states, time.perf_counter() - t0,
                smoothed.smoothed)
    return plan, smoothed


def plan_path(env: Env, state: State, config: OMPLConfig = OMPLConfig(), goals: np.ndarray | None = None,
              spline: SplineConfig = SplineConfig(), checks: Checks | None = None) -> Plan:
    """A clear path from the commanded configuration of one env `state` to one of
    `goals` (G, nq; default the scene's goal configuration): OMPL's path,
    shortcut and smoothed. `iterations` counts its motion checks, `nodes` its state
    checks; `checks` (where given) accumulates what they cost."""
    return _plan(env, state, config, goals, spline, checks)[0]


def plan_trajectory(env: Env, state: State, config: OMPLConfig = OMPLConfig(), goals: np.ndarray | None = None,
                    spline: SplineConfig = SplineConfig(),
                    timing: TimingConfig = TimingConfig()) -> tuple[Plan, Trajectory | None]:
    """plan_path's plan and its time-optimal trajectory at the env's control period
    (None without a plan): the joint targets of consecutive control steps."""
    plan, smoothed = _plan(env, state, config, goals, spline, None)
    return plan, (None if smoothed is None else timed(env, smoothed, timing))
