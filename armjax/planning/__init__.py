"""Planning in joint space around the obstacles, from Cartesian goals.

- `config`: the settings of the modules below, each with its one default
  (`planning.*` of the run's config); pure Python, so the config schema
  imports it without OMPL, TOPP-RA or JAX.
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
  whole stack (IK → OMPL → spline + TOPP-RA → tracking policy) played;
  `python -m armjax plan {bank,run}` runs them.

OMPL's RRTConnect is the default planner: side by side with a hand-written
RRT* on the same held-out scenes it found as many plans, as short, 15 times
faster (benchmarks/results/REPORT.md), so the hand-written one is gone.

The package imports its modules when a name is first asked for (PEP 562), so
that `import armjax.planning.config` costs no OMPL, TOPP-RA or JAX import.
"""

from __future__ import annotations

import importlib
from typing import Any

from armjax.planning.config import (BankConfig, CheckConfig, IKConfig, OMPLConfig, PlanningConfig, SplineConfig,
                                    TimingConfig)

# the names `from armjax.planning import X` gives beyond config's, and the module each comes from
_LAZY = {
    "Checker": "checker", "Plan": "checker", "densify": "checker", "follow": "checker", "shortcut": "checker",
    "IKOutcome": "ik", "IKResult": "ik", "solve_ik": "ik", "solve_ik_target": "ik",
    "PLANNERS": "planners", "Checks": "planners", "plan_path": "planners", "plan_trajectory": "planners",
    "Trajectory": "trajectory",
}
_MODULES = ("bank", "checker", "ik", "planners", "stack", "trajectory")


def __getattr__(name: str) -> Any:
    if name in _MODULES:
        return importlib.import_module(f"{__name__}.{name}")
    if name in _LAZY:
        value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value  # asked once: later lookups skip this function
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | set(_MODULES))


__all__ = ["BankConfig", "CheckConfig", "IKConfig", "OMPLConfig", "PlanningConfig", "SplineConfig", "TimingConfig",
           "Checker", "Plan", "densify", "follow", "shortcut", "IKOutcome", "IKResult", "solve_ik", "solve_ik_target",
           "planners", "trajectory", "PLANNERS", "Checks", "plan_path", "plan_trajectory", "Trajectory"]
