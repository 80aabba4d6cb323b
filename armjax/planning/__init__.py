"""Planning in joint space around the obstacles, from Cartesian goals.

- `rrt`: the hand-written RRT*, shortcuts, a cubic B-spline, and the
  batched collision checker every planner here uses (the env's own analytic
  capsule distances: table, obstacles, the arm itself).
- `ik`: goal configurations from Cartesian targets, batched damped least
  squares from many restarts, kept only where collision-free; unreachable
  targets are reported, never solved wrongly.
- `planners`: OMPL's planners by name (RRTConnect, RRTstar, InformedRRTstar,
  BITstar) on the same checker, one batched call per state and per motion;
  `planners.plan_path` returns rrt.py's `Plan`, to any of several goals.
- `trajectory`: the shortcut path's SciPy B-spline, re-checked, and its
  time-optimal timing by TOPP-RA (toppra) under the joint velocity and
  acceleration limits, sampled every control period.
"""

from armjax.planning import planners, trajectory
from armjax.planning.ik import IKConfig, IKOutcome, IKResult, solve_ik, solve_ik_target
from armjax.planning.planners import PLANNERS, Checks, OMPLConfig
from armjax.planning.rrt import (
    Checker,
    Plan,
    PlannerConfig,
    bspline,
    densify,
    follow,
    plan_path,
    rrt_star,
    shortcut,
)
from armjax.planning.trajectory import SplineConfig, TimingConfig, Trajectory

__all__ = ["Checker", "Plan", "PlannerConfig", "bspline", "densify", "follow", "plan_path", "rrt_star", "shortcut",
           "IKConfig", "IKOutcome", "IKResult", "solve_ik", "solve_ik_target",
           "planners", "trajectory", "PLANNERS", "Checks", "OMPLConfig", "SplineConfig", "TimingConfig", "Trajectory"]
