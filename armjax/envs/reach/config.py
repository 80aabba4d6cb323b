"""`ReachConfig`: every setting of the reach tasks and its one default.

The named presets (`armjax/configs/env/*.yaml`) hold only what they change;
`armjax.envs.make(name)` and `python train.py env=<name>` both read them.
"""

from __future__ import annotations

import dataclasses

from armjax import schema
from armjax.physics import BACKENDS
from armjax.envs.reach.rewards import DEFAULT_REWARD_SCALES

TARGET_REGIONS = ("home", "full")
SUCCESS_MODES = ("touch", "settle")
# the allowed values of each numeric setting (armjax.schema.check)
LIMITS = {
    "ctrl_dt": "> 0", "episode_length": ">= 1", "success_radius": "> 0", "target_range": "> 0",
    "init_noise": ">= 0", "velocity_obs_scale": "> 0", "target_fine_scale": ">= 0",
    "joint_limit_fraction": "(0, 1]", "min_obstacles": ">= 0", "max_obstacles": ">= 0",
    "capsule_probability": "[0, 1]", "obstacle_path_offset": ">= 0", "obstacle_margin": ">= 0",
    "clearance_obs_scale": "> 0", "proximity_margin": "> 0", "proximity_fade": ">= 0", "sample_candidates": ">= 1",
    "obstacle_candidates": ">= 1", "action_noise": ">= 0", "history": ">= 1", "settle_speed": "> 0", "workspace_scale": "[0, 1]", "self_margin": ">= 0",
    "settle_steps": ">= 1", "self_proximity_margin": "> 0", "track_residual": "(0, 1]",
}
# per-env task parameters a curriculum may set at reset (armjax/curriculum.py);
# without them the config's values are used as Python constants
TASK_KEYS = ("min_obstacles", "max_obstacles", "obstacle_scale", "obstacle_path_offset", "target_range",
             "workspace_scale")


@dataclasses.dataclass(frozen=True)
class ReachConfig:
    name: str = "arm_reach"  # the preset this config was made from
    scene: str = "scene_reach"
    physics: str = "auto"  # mujoco | mjx | chain | auto
    constraints: bool = False  # MuJoCo's joint-limit solver (targets are clipped anyway)
    ctrl_dt: float = 0.02
    episode_length: int = 100
    success_radius: float = 0.02
    # targets: end-effector positions of joint configurations drawn within
    # ±target_range rad of the home pose ("home"), or from the whole joint
    # range ("full"), kept only if above min_target_height and table-clear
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
    velocity_limits: tuple[float, ...] = (3.14, 3.14, 3.14, 2.6, 2.6, 2.6)
    velocity_obs_scale: float = 5.0  # observation: tanh(qvel / scale)
    # m; > 0 adds tanh(end-effector→target / scale): the same vector at a
    # centimetre scale, where the workspace-scaled one is nearly zero
    target_fine_scale: float = 0.0
    joint_limit_fraction: float = 0.95
    table_height: float = 0.0
    table_collision: bool = True
    # the arm's links against each other, over the checked pairs of the
    # allowed-collision matrix mjcf/<acm>.acm.json (armjax.self_collision)
    self_collision: bool = True
    acm: str = "aubo_i5"
    self_margin: float = 0.005  # m between links kept in sampled start and goal poses
    # observe each checked link pair's clearance (scaled as clearance_obs_scale
    # scales the obstacles'), so the policy sees itself coming close to itself
    self_clearance_obs: bool = False
    self_proximity_margin: float = 0.01  # m, for the "self_proximity" reward term
    # m: a command that would bring two checked links closer than this, and
    # closer than the current targets have them, is not applied (the targets
    # hold): the arm is never commanded into itself; null: off
    self_guard: float | None = None
    # "touch": success, and the episode's end, at the first step within
    # success_radius; "settle": the end effector must stay within the radius,
    # slower than settle_speed (m/s), for settle_steps control steps
    success_mode: str = "touch"
    settle_speed: float = 0.05
    settle_steps: int = 10
    reward_scales: dict[str, float] = dataclasses.field(default_factory=lambda: dict(DEFAULT_REWARD_SCALES))
    # obstacles: how many per episode (uniform in [min, max]), their sizes and
    # how far from the straight start→target line they are placed
    min_obstacles: int = 0
    max_obstacles: int = 0
    obstacle_radius: tuple[float, float] = (0.03, 0.06)
    obstacle_half_length: tuple[float, float] = (0.04, 0.10)
    capsule_probability: float = 0.5
    obstacle_path_offset: float = 0.06
    obstacle_path_span: tuple[float, float] = (0.3, 0.7)
    obstacle_margin: float = 0.03  # free space kept around start and goal poses
    clearance_obs_scale: float = 0.2  # observation: clip(clearance, 0, s) / s
    # observe each link's clearance to its nearest obstacle (as above, scaled)
    link_clearance_obs: bool = False
    proximity_margin: float = 0.05  # m, for the "proximity" reward term
    # m; closer than this to the target the proximity term fades linearly to zero
    proximity_fade: float = 0.0
    # candidates drawn per reset; the first valid one is used (≈77% of
    # "home" targets are valid, so 8 candidates fail about once in 10^5)
    sample_candidates: int = 8
    obstacle_candidates: int = 16
    # --- sim-to-real gap (armjax/envs/robust.py); all off by default, and off
    # costs nothing: none of it is traced unless configured.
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
    # --- tracking a plan (armjax/envs/reach/track.py): scenes come from this
    # bank of planned trajectories instead of being drawn; the policy observes
    # the plan's joint targets these many control steps ahead
    track_bank: str | None = None
    track_lookahead: tuple[int, ...] = (1, 2, 4, 8)
    # the policy's action is added to the increment that puts the commanded
    # targets on the plan's next one (then clipped to [-1, 1]): a zero action
    # replays the plan, and catches up at full speed after a push
    track_feedforward: bool = False
    # with it, after the plan's last target the policy's share fades linearly
    # to nothing over this many control steps, so that the targets come to
    # rest on the goal configuration (None: the policy keeps it)
    track_fade: int | None = None
    # with it, the largest share of a joint's step the policy may add to or
    # take from the feedforward's: the commanded targets stay within this
    # fraction of a step of the plan
    track_residual: float = 1.0

    def __post_init__(self):
        schema.check(self, LIMITS, "env.")
        if self.self_clearance_obs and not self.self_collision:
            raise ValueError("env.self_clearance_obs=true needs env.self_collision=true (the pairs it observes)")
        if self.self_guard is not None and (self.self_guard < 0 or not self.self_collision):
            raise ValueError(f"env.self_guard={self.self_guard}: needs env.self_collision=true and a margin >= 0 m "
                             "(or null: off)")
        for key, choices in (("target_region", TARGET_REGIONS), ("start_region", TARGET_REGIONS),
                             ("success_mode", SUCCESS_MODES)):
            if getattr(self, key) not in choices:
                raise ValueError(f"env.{key}={getattr(self, key)!r}; choose one of {', '.join(choices)}")
        if not self.track_lookahead or min(self.track_lookahead) < 1:
            raise ValueError(f"env.track_lookahead={self.track_lookahead}: need one or more steps, each >= 1")
        if self.track_feedforward and not self.track_bank:
            raise ValueError("env.track_feedforward=true needs a plan to follow: set env.track_bank")
        if self.track_fade is not None and (self.track_fade < 1 or not self.track_feedforward):
            raise ValueError(f"env.track_fade={self.track_fade}: needs env.track_feedforward=true and >= 1 "
                             "steps (or null: no fade)")
        if self.physics not in BACKENDS and not str(self.physics).startswith("${"):
            raise ValueError(f"env.physics={self.physics!r}; choose one of {', '.join(BACKENDS)}")

    @property
    def has_obstacles(self) -> bool:
        return self.max_obstacles > 0
