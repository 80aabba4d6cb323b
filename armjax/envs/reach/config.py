"""`ReachConfig`: every setting of the reach tasks and its one default.

The task's core settings sit at the top level; each optional part of the
task has its group (`obstacles`, `self_collision`, `success`, `robust`),
read by that part's module alone. The named presets
(`armjax/configs/env/*.yaml`) hold only what they change;
`armjax.envs.make(name)` and `python train.py env=<name>` both read them.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from armjax import schema
from armjax.envs import robust
from armjax.envs.reach.rewards import DEFAULT_REWARD_SCALES
from armjax.physics import BACKENDS

TARGET_REGIONS = ("home", "full")
SUCCESS_MODES = ("touch", "settle")
OBSTACLE_SLOTS = 3  # obstacle bodies in scene_reach.xml: the most a scene holds
# per-env task parameters a curriculum may set at reset (armjax/curriculum.py);
# without them the config's values are used as Python constants: the obstacle
# count range (obstacles.min_count, max_count), a factor on their size, their
# offset from the path (obstacles.path_offset), target_range, workspace_scale
TASK_KEYS = ("min_obstacles", "max_obstacles", "obstacle_scale", "obstacle_path_offset", "target_range",
             "workspace_scale")


def _choice(prefix: str, key: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{prefix}{key}={value!r}; choose one of {', '.join(choices)}")


@dataclasses.dataclass(frozen=True)
class ObstacleConfig:
    """Obstacles near the start→target line (armjax/envs/reach/obstacles.py)."""

    # how many per episode (uniform in [min_count, max_count]); 0: no obstacles
    min_count: int = 0
    max_count: int = 0
    radius: tuple[float, float] = (0.03, 0.06)  # m, uniform in [lo, hi]
    half_length: tuple[float, float] = (0.04, 0.10)  # m, of a capsule's axis
    capsule_probability: float = 0.5  # else a sphere
    # m: the std of an obstacle's offset from the straight start→target line,
    # at a point drawn along path_span of it (fractions of its length)
    path_offset: float = 0.06
    path_span: tuple[float, float] = (0.3, 0.7)
    # candidates drawn per slot and reset; each slot takes the first clear of
    # the start and goal poses (an empty slot if none is)
    candidates: int = 16
    # observe each link's clearance to its nearest obstacle (scaled as
    # clearance_obs_scale scales the nearest one's)
    link_clearance_obs: bool = False
    proximity_margin: float = 0.05  # m, for the "proximity" reward term

    LIMITS: ClassVar[dict[str, str]] = {
        "min_count": ">= 0", "max_count": f"[0, {OBSTACLE_SLOTS}]", "capsule_probability": "[0, 1]",
        "path_offset": ">= 0", "candidates": ">= 1", "proximity_margin": "> 0",
    }

    def __post_init__(self):
        schema.check(self, self.LIMITS, "env.obstacles.")
        if self.min_count > self.max_count:
            raise ValueError(f"env.obstacles.min_count={self.min_count}: must be <= max_count={self.max_count}")

    @property
    def enabled(self) -> bool:
        return self.max_count > 0


@dataclasses.dataclass(frozen=True)
class SelfCollisionConfig:
    """The arm's links against each other (armjax/envs/reach/self_collision.py)."""

    # count a collision of two links over the checked pairs of the
    # allowed-collision matrix (armjax.self_collision): the one of the model
    # <acm> (mjcf/<acm>.acm.json), or null: the arm's (stored beside its
    # file, else computed once and stored)
    enabled: bool = True
    acm: str | None = None
    margin: float = 0.005  # m between links kept in sampled start and goal poses
    # observe each checked link pair's clearance (scaled by clearance_obs_scale),
    # so the policy sees itself coming close to itself
    clearance_obs: bool = False
    proximity_margin: float = 0.01  # m, for the "self_proximity" reward term
    # m: a command that would bring two checked links closer than this, and
    # closer than the current targets have them, is not applied (the targets
    # hold): the arm is never commanded into itself; null: off
    guard: float | None = None

    LIMITS: ClassVar[dict[str, str]] = {"margin": ">= 0", "proximity_margin": "> 0", "guard": ">= 0"}

    def __post_init__(self):
        schema.check(self, self.LIMITS, "env.self_collision.")
        if self.clearance_obs and not self.enabled:
            raise ValueError("env.self_collision.clearance_obs=true needs env.self_collision.enabled=true "
                             "(the pairs it observes)")
        if self.guard is not None and not self.enabled:
            raise ValueError(f"env.self_collision.guard={self.guard}: needs env.self_collision.enabled=true "
                             "(or null: off)")


@dataclasses.dataclass(frozen=True)
class SuccessConfig:
    """When a reach succeeds (armjax/envs/reach/success.py)."""

    # "touch": success, and the episode's end, at the first step within
    # radius; "settle": the end effector must stay within the radius, slower
    # than settle_speed (m/s), for settle_steps control steps
    mode: str = "touch"
    radius: float = 0.02  # m from the target
    settle_speed: float = 0.05
    settle_steps: int = 10

    LIMITS: ClassVar[dict[str, str]] = {"radius": "> 0", "settle_speed": "> 0", "settle_steps": ">= 1"}

    def __post_init__(self):
        schema.check(self, self.LIMITS, "env.success.")
        _choice("env.success.", "mode", self.mode, SUCCESS_MODES)


@dataclasses.dataclass(frozen=True)
class RobustConfig:
    """The sim-to-real gap (armjax/envs/reach/sim_to_real.py); all off by
    default, and off costs nothing: none of it is traced unless configured."""

    # per-episode multipliers drawn uniformly in [lo, hi] (null: not randomized)
    mass_scale: tuple[float, float] | None = None  # link masses and inertias
    damping_scale: tuple[float, float] | None = None  # joint damping
    armature_scale: tuple[float, float] | None = None  # joint armature
    gain_scale: tuple[float, float] | None = None  # servo stiffness kp
    # the policy's action reaches the arm this many control steps late, drawn
    # per episode uniformly from [lo, hi]
    action_delay: tuple[int, int] = (0, 0)
    action_noise: float = 0.0  # std of Gaussian noise on the applied action ([-1, 1] units)
    # std of per-step Gaussian noise on what the policy observes: joint angles
    # (rad), joint velocities (rad/s), target and obstacle positions (m)
    obs_noise: dict[str, float] = dataclasses.field(
        default_factory=lambda: {"qpos": 0.0, "qvel": 0.0, "target": 0.0, "obstacles": 0.0}
    )
    history: int = 1  # the observation stacks this many latest frames (newest first)

    LIMITS: ClassVar[dict[str, str]] = {"action_noise": ">= 0", "history": ">= 1"}

    def __post_init__(self):
        schema.check(self, self.LIMITS, "env.robust.")
        for key in robust.DYNAMICS_OPTIONS:
            robust.check_range(f"env.robust.{key}", getattr(self, key))
        robust.check_delay(self.action_delay)
        robust.check_obs_noise(self.obs_noise)

    @property
    def noisy_obs(self) -> bool:
        return any(v > 0 for v in self.obs_noise.values())


@dataclasses.dataclass(frozen=True)
class ReachConfig:
    """A reach task: the arm, its targets, the reward, and its optional parts."""

    name: str = "arm_reach"  # the preset this config was made from
    family: str = "reach"  # the task family (armjax.envs.FAMILIES): its env class and config
    scene: str = "scene_reach"  # mjcf/<scene>.xml: the table, target and obstacle slots around the arm
    # the arm: a shipped one (mjcf/<name>.urdf + .xml) or a path to a .urdf or
    # .xml (armjax/robots.py); `python train.py robot=<name or path>` sets it
    robot: str = "aubo_i5"
    physics: str = "auto"  # mujoco | mjx | chain | auto
    constraints: bool = False  # MuJoCo's joint-limit solver (targets are clipped anyway)
    ctrl_dt: float = 0.02
    episode_length: int = 100
    # targets: end-effector positions of joint configurations drawn within
    # ±target_range rad of the home pose ("home"), or from the whole joint
    # range ("full"), kept only if above min_target_height and clear
    target_region: str = "home"
    target_range: float = 1.0
    min_target_height: float = 0.1
    # start poses: home ± init_noise rad ("home"), or a configuration drawn
    # from the whole joint range ("full"), clear of the table and of itself
    start_region: str = "home"
    # "full" regions are drawn from home + workspace_scale × (uniform − home):
    # a curriculum widens them from near home (0) to the whole range (1)
    workspace_scale: float = 1.0
    init_noise: float = 0.1  # start pose: home ± this, rad
    # candidates drawn per reset; the first valid one is used (≈77% of
    # "home" targets are valid, so 8 candidates fail about once in 10^5)
    sample_candidates: int = 8
    # rad/s per joint; null: the arm's (its URDF's, recorded by the converter)
    velocity_limits: tuple[float, ...] | None = None
    velocity_obs_scale: float = 5.0  # observation: tanh(qvel / scale)
    # m; > 0 adds tanh(end-effector→target / scale): the same vector at a
    # centimetre scale, where the workspace-scaled one is nearly zero
    target_fine_scale: float = 0.0
    # observe (sin q, cos q) of each joint whose range spans more than a full
    # turn (a UR's ±2π): q and q ± 2π are one pose. Off by default: on
    # arm_reach (starts near home) the normalised cosines of nearly still
    # angles cost the UR5e 7 points (benchmarks/results/choices.md)
    turn_obs: bool = False
    joint_limit_fraction: float = 0.95
    table_height: float = 0.0
    table_collision: bool = True
    # m of free space kept between sampled start and goal poses and the world
    # (the table where it is checked, the obstacles)
    pose_margin: float = 0.03
    # observation of every clearance (obstacles, links): clip(clearance, 0, s) / s
    clearance_obs_scale: float = 0.2
    # m; closer than this to the target the proximity terms ("proximity",
    # "self_proximity") fade linearly to zero
    proximity_fade: float = 0.0
    reward_scales: dict[str, float] = dataclasses.field(default_factory=lambda: dict(DEFAULT_REWARD_SCALES))
    success: SuccessConfig = dataclasses.field(default_factory=SuccessConfig)
    obstacles: ObstacleConfig = dataclasses.field(default_factory=ObstacleConfig)
    self_collision: SelfCollisionConfig = dataclasses.field(default_factory=SelfCollisionConfig)
    robust: RobustConfig = dataclasses.field(default_factory=RobustConfig)

    FAMILY: ClassVar[str] = "reach"
    REWARD_TERMS: ClassVar[tuple[str, ...]] = tuple(DEFAULT_REWARD_SCALES)
    # the allowed values of each numeric setting (armjax.schema.check)
    LIMITS: ClassVar[dict[str, str]] = {
        "ctrl_dt": "> 0", "episode_length": ">= 1", "target_range": "> 0", "init_noise": ">= 0",
        "sample_candidates": ">= 1", "velocity_obs_scale": "> 0", "target_fine_scale": ">= 0",
        "joint_limit_fraction": "(0, 1]", "workspace_scale": "[0, 1]", "pose_margin": ">= 0",
        "clearance_obs_scale": "> 0", "proximity_fade": ">= 0",
    }

    def __post_init__(self):
        schema.check(self, self.LIMITS, "env.")
        if self.family != self.FAMILY:
            raise ValueError(f"env.family={self.family!r}: {type(self).__name__} is the {self.FAMILY!r} family's")
        _choice("env.", "target_region", self.target_region, TARGET_REGIONS)
        _choice("env.", "start_region", self.start_region, TARGET_REGIONS)
        if not str(self.physics).startswith("${"):
            _choice("env.", "physics", self.physics, BACKENDS)
        unknown = sorted(set(self.reward_scales) - set(self.REWARD_TERMS))
        if unknown:
            raise ValueError(f"env.reward_scales: unknown reward terms {unknown}; valid: {', '.join(self.REWARD_TERMS)}")
