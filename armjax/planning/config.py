"""The planning settings, each with its one default: `planning.*` of the run's config.

    planning.ik.*       IKConfig: goal configurations from Cartesian targets (`ik`)
    planning.ompl.*     OMPLConfig: the joint-space search and its collision check (`planners`)
    planning.spline.*   SplineConfig: the re-checked B-spline through the path (`trajectory`)
    planning.timing.*   TimingConfig: TOPP-RA's velocity and acceleration limits (`trajectory`)
    planning.scenes, scene_seed        the training bank (`python -m armjax plan bank`)
    planning.episodes, hard            the held-out scenes the stack plays (`plan run`)
    planning.ik_seed, workers          both

Pure Python (dataclasses and `armjax.schema`), so that the run's config
schema imports it without OMPL, TOPP-RA, SciPy or JAX; the modules that use
a setting import its class from here. Every class validates itself, naming
the setting's full key (`planning.ompl.planner='X'; choose one of ...`).
`CheckConfig` is the checker's own and no key of the tree: the planners
build it from `planning.ompl.margin` and `planning.ompl.resolution`.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from armjax import schema

# OMPL's planners by their class names in `ompl.geometric`; `planners.PLANNERS`
# is built from these, the default first
PLANNER_NAMES = ("RRTConnect", "RRTstar", "InformedRRTstar", "BITstar")
# OMPL's path simplification before the shortcuts: none; dropping vertices
# (a few motion checks); or its whole simplifier until nothing improves
SIMPLIFY = ("none", "reduce", "max")


def _choice(key: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{key}={value!r}; choose one of {', '.join(choices)}")


@dataclasses.dataclass(frozen=True)
class CheckConfig:
    # m: every checked configuration clears obstacles and table by this much;
    # the arm trails its targets, so the margin also covers the tracking error
    # (40 held-out scenes played at half speed: 1 cm gave collisions, 2 cm none)
    margin: float = 0.02
    resolution: float = 0.02  # rad between the checked configurations along a segment

    def __post_init__(self) -> None:
        if self.margin < 0:
            raise ValueError(f"margin={self.margin}: must be >= 0")
        if self.resolution <= 0:
            raise ValueError(f"resolution={self.resolution}: must be > 0")


@dataclasses.dataclass(frozen=True)
class IKConfig:
    restarts: int = 64  # initial configurations per target, spread over the joint limits
    iterations: int = 25  # damped-least-squares steps from each
    # m: the damping λ of dq = Jᵀ(JJᵀ + λ²I)⁻¹e; it keeps steps bounded near
    # singular poses, where the arm's Jacobian loses a direction
    damping: float = 0.02
    # rad: the longest step (Euclidean in joint space); far-off first guesses
    # converge in fewer steps with long ones (100 held-out targets, 64 restarts:
    # 0.3 rad gives 59 % of restarts within 1 mm after 20 steps, 1 rad 71 %)
    max_step: float = 1.0
    tolerance: float = 1e-3  # m: the largest position error a solution may have
    margin: float = 0.02  # m from table and obstacles: CheckConfig's, so the planner accepts the goal
    self_margin: float = 0.0  # m between links (the planner's self check is >= 0)
    solutions: int = 8  # the most goal configurations returned per target (padded)
    distinct: float = 0.1  # rad: solutions closer than this (Euclidean) count as one

    LIMITS: ClassVar[dict[str, str]] = {
        "restarts": ">= 1", "iterations": ">= 1", "solutions": ">= 1", "damping": "> 0", "max_step": "> 0",
        "tolerance": "> 0", "margin": ">= 0", "self_margin": ">= 0", "distinct": ">= 0",
    }

    def __post_init__(self) -> None:
        schema.check(self, self.LIMITS, "planning.ik.")
        if self.solutions > self.restarts:
            raise ValueError(f"planning.ik.solutions={self.solutions}: must be <= planning.ik.restarts={self.restarts}")


@dataclasses.dataclass(frozen=True)
class OMPLConfig:
    planner: str = "RRTConnect"  # one of PLANNER_NAMES
    time_limit: float = 1.0  # s of wall clock per plan, then "no plan"
    # m: as CheckConfig's (1 cm gave collisions when played, 2 cm none)
    margin: float = 0.02
    # rad between the checked configurations of a motion: 0.134 % of the
    # 14.9 rad extent of the 6-joint box (±3.05 rad each), OMPL's resolution
    resolution: float = 0.02
    # rad: the longest edge a tree grows (RRT planners). 20 held-out scenes,
    # RRTConnect: 0.5 → p50 11 ms, path 2.12 rad; 1 → 7 ms, 2.56; 2 → 5 ms,
    # 3.73; OMPL's own default (20 % of the extent, 3 rad) → 7 ms, 5.54
    range: float = 1.0
    # optimizing planners: motion checks after the first solution before they stop
    improve_motions: int = 200
    # BIT*'s samples per batch, one state callback each (OMPL's default 100:
    # 20 scenes, p50 215 ms; 50: 147 ms, the same path length)
    batch_samples: int = 50
    simplify: str = "reduce"  # one of SIMPLIFY
    # configurations per checker call (Checker.chunk): a longer motion takes
    # several, coarse to fine, stopping at the first collision (64: a `range`
    # edge in one call)
    motion_batch: int = 64
    # rad: OMPL's path is cut into pieces this long before the greedy
    # shortcuts, which then cut corners mid-edge too
    shortcut_spacing: float = 0.5
    # RRTConnect, which stops at its first solution: runs with seeds seed,
    # seed + 1, ... within the one time limit, the shortest path kept (a first
    # way round an obstacle may be long, another run's not; the optimizing
    # planners improve their one run instead, `improve_motions`). 60 held-out
    # scenes: paths > 85 control steps at half speed, 12 with 1 run, 7 with 3,
    # 4 with 5 (the hand-written RRT*: 3); p50 9, 19, 30 ms
    runs: int = 5
    seed: int = 1  # OMPL's seed, > 0 (OMPL takes no 0)

    LIMITS: ClassVar[dict[str, str]] = {
        "time_limit": "> 0", "resolution": "> 0", "range": "> 0", "shortcut_spacing": "> 0", "margin": ">= 0",
        "improve_motions": ">= 0", "batch_samples": ">= 1", "runs": ">= 1", "seed": ">= 1",
    }

    def __post_init__(self) -> None:
        _choice("planning.ompl.planner", self.planner, PLANNER_NAMES)
        _choice("planning.ompl.simplify", self.simplify, SIMPLIFY)
        schema.check(self, self.LIMITS, "planning.ompl.")
        if self.motion_batch < 16 or self.motion_batch & (self.motion_batch - 1):
            raise ValueError(f"planning.ompl.motion_batch={self.motion_batch}: must be a power of two >= 16 "
                             "(the checker's sizes)")


@dataclasses.dataclass(frozen=True)
class SplineConfig:
    # rad: the longest gap between control points along the polyline, loosest
    # first; tighter ones hug the polyline closer where a looser curve cuts
    # into the margin
    spacings: tuple[float, ...] = (0.3, 0.15, 0.075)
    samples: int = 200  # curve samples, densified to the checker's resolution for the check
    degree: int = 3  # cubic: continuous acceleration along the path

    LIMITS: ClassVar[dict[str, str]] = {"samples": ">= 2", "degree": "[1, 5]"}

    def __post_init__(self) -> None:
        # OmegaConf gives a list: a tuple keeps the config hashable and equal to the default's
        object.__setattr__(self, "spacings", tuple(self.spacings))
        if not self.spacings or any(s <= 0 for s in self.spacings):
            raise ValueError(f"planning.spline.spacings={list(self.spacings)}: need at least one, each > 0")
        schema.check(self, self.LIMITS, "planning.spline.")


@dataclasses.dataclass(frozen=True)
class TimingConfig:
    # fractions of env.velocity_limits and rad/s², every joint. Played
    # in 2 s held-out episodes (benchmarks/planners.py, 40 scenes, RRTConnect
    # paths): 0.5 and 4 rad/s² time out in 12 (70 % success); 1.0 and 8 (full
    # speed reached in 0.33-0.39 s) succeed in 95 % without a collision, the
    # ramps keeping the arm on its targets; 1.0 and 20 collide in 5 %. A
    # choice for the simulated arm, not a datasheet figure.
    velocity_scale: float = 1.0
    acceleration: float = 8.0
    # rad of path between TOPP-RA's gridpoints: half the checker's resolution,
    # where the limits hold between gridpoints to within 6 % (then slowed to them)
    grid_step: float = 0.01

    LIMITS: ClassVar[dict[str, str]] = {"velocity_scale": "(0, 1]", "acceleration": "> 0", "grid_step": "> 0"}

    def __post_init__(self) -> None:
        schema.check(self, self.LIMITS, "planning.timing.")


@dataclasses.dataclass(frozen=True)
class BankConfig:
    """What `bank.plan_bank` plans each scene with."""

    ik: IKConfig = dataclasses.field(default_factory=IKConfig)
    ompl: OMPLConfig = dataclasses.field(default_factory=OMPLConfig)
    spline: SplineConfig = dataclasses.field(default_factory=SplineConfig)
    timing: TimingConfig = dataclasses.field(default_factory=TimingConfig)
    seed: int = 0  # IK's key


@dataclasses.dataclass(frozen=True)
class PlanningConfig:
    """`planning.*`: the stack's planning, and the scenes `plan bank` and
    `plan run` plan. The task is the config's `env`; output paths are the
    commands' arguments."""

    ik: IKConfig = dataclasses.field(default_factory=IKConfig)
    ompl: OMPLConfig = dataclasses.field(default_factory=OMPLConfig)
    spline: SplineConfig = dataclasses.field(default_factory=SplineConfig)
    timing: TimingConfig = dataclasses.field(default_factory=TimingConfig)
    ik_seed: int = 0  # IK's key (BankConfig.seed)
    # `plan bank`: training scenes planned, and their seed (never the held-out
    # scenes' own, scenes.HELDOUT_SEED)
    scenes: int = 8192
    scene_seed: int = 1
    # `plan run`: held-out scenes played; `hard`: the hard set, an obstacle on
    # the straight line (stack.held_out)
    episodes: int = 1000
    hard: bool = False
    # processes that plan scenes side by side (each starts in a few seconds)
    workers: int = 1

    LIMITS: ClassVar[dict[str, str]] = {"ik_seed": ">= 0", "scenes": ">= 1", "scene_seed": ">= 0",
                                        "episodes": ">= 1", "workers": ">= 1"}

    def __post_init__(self) -> None:
        schema.check(self, self.LIMITS, "planning.")

    @property
    def bank(self) -> BankConfig:
        """The planning of each scene, as `bank.plan_bank` takes it."""
        return BankConfig(ik=self.ik, ompl=self.ompl, spline=self.spline, timing=self.timing, seed=self.ik_seed)


__all__ = ["PLANNER_NAMES", "SIMPLIFY", "BankConfig", "CheckConfig", "IKConfig", "OMPLConfig", "PlanningConfig",
           "SplineConfig", "TimingConfig"]
