"""Planning in joint space around the obstacles, from Cartesian goals.

- `checker`: the batched collision check every planner here uses (the env's
  own analytic capsule distances: table, obstacles, the arm itself), greedy
  shortcuts, and `follow` (a path as joint-target increments).
- `ik`: goal configurations from Cartesian targets, batched damped least
  squares from many restarts, kept only where collision-free; unreachable
  targets are reported, never solved wrongly.
- `planners`: OMPL's planners by name (RRTConnect, RRTstar, InformedRRTstar,
  BITstar) on that checker, one batched call per state and per motion;
  `planners.plan_path` returns a `Plan`, to any of several goals.
- `trajectory`: the shortcut path's SciPy B-spline, re-checked, and its
  time-optimal timing by TOPP-RA (toppra) under the joint velocity and
  acceleration limits, sampled every control period.
- `bank`, `stack`: scene banks planned ahead for the tracking task, and the
  whole stack (IK → OMPL → spline + TOPP-RA → tracking policy) played.

OMPL's RRTConnect is the default planner: side by side with a hand-written
RRT* on the same held-out scenes it found as many plans, as short, 15 times
faster (benchmarks/results/REPORT.md), so the hand-written one is gone.
"""

from armjax.planning import planners, trajectory
from armjax.planning.checker import CheckConfig, Checker, Plan, densify, follow, shortcut
from armjax.planning.ik import IKConfig, IKOutcome, IKResult, solve_ik, solve_ik_target
from armjax.planning.planners import PLANNERS, Checks, OMPLConfig, plan_path, plan_trajectory
from armjax.planning.trajectory import SplineConfig, TimingConfig, Trajectory

__all__ = ["CheckConfig", "Checker", "Plan", "densify", "follow", "shortcut",
           "IKConfig", "IKOutcome", "IKResult", "solve_ik", "solve_ik_target",
           "planners", "trajectory", "PLANNERS", "Checks", "OMPLConfig", "plan_path", "plan_trajectory",
           "SplineConfig", "TimingConfig", "Trajectory"]
