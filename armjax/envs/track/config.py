"""`ArmTrackConfig`: a reach task's settings and the plan it tracks (`track`)."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from armjax import schema
from armjax.envs.reach.config import ReachConfig
from armjax.envs.reach.rewards import DEFAULT_REWARD_SCALES

TRACK_REWARD_SCALES: dict[str, float] = {
    # per step × the joint-space distance (rad) from the plan's target at this
    # step, and × the fraction of the plan the arm advanced this step (nearest
    # waypoint)
    "tracking": 0.0,
    "progress": 0.0,
}


@dataclasses.dataclass(frozen=True)
class TrackConfig:
    """The plan (armjax/envs/track/): scenes come from a bank of planned
    trajectories instead of being drawn."""

    # the bank (.npz) the scenes come from: python -m armjax plan bank -o <file>
    bank: str | None = None
    # the policy observes the plan's joint targets these many control steps ahead
    lookahead: tuple[int, ...] = (1, 2, 4, 8)
    # the policy's action is added to the increment that puts the commanded
    # targets on the plan's next one (then clipped to [-1, 1]): a zero action
    # replays the plan, and catches up at full speed after a push
    feedforward: bool = False
    # with it, after the plan's last target the policy's share fades linearly
    # to nothing over this many control steps, so that the targets come to
    # rest on the goal configuration (null: the policy keeps it)
    fade: int | None = None
    # with it, the largest share of a joint's step the policy may add to or
    # take from the feedforward's: the commanded targets stay within this
    # fraction of a step of the plan
    residual: float = 1.0

    LIMITS: ClassVar[dict[str, str]] = {"fade": ">= 1", "residual": "(0, 1]"}

    def __post_init__(self):
        schema.check(self, self.LIMITS, "env.track.")
        if not self.lookahead or min(self.lookahead) < 1:
            raise ValueError(f"env.track.lookahead={list(self.lookahead)}: need one or more steps, each >= 1")
        if self.fade is not None and not self.feedforward:
            raise ValueError(f"env.track.fade={self.fade}: needs env.track.feedforward=true (or null: no fade)")


@dataclasses.dataclass(frozen=True)
class ArmTrackConfig(ReachConfig):
    """A reach task whose scenes, and the path to each target, come from a plan."""

    name: str = "arm_track"
    family: str = "track"
    reward_scales: dict[str, float] = dataclasses.field(
        default_factory=lambda: {**DEFAULT_REWARD_SCALES, **TRACK_REWARD_SCALES})
    track: TrackConfig = dataclasses.field(default_factory=TrackConfig)

    FAMILY: ClassVar[str] = "track"
    REWARD_TERMS: ClassVar[tuple[str, ...]] = (*DEFAULT_REWARD_SCALES, *TRACK_REWARD_SCALES)
