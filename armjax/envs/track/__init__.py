"""The tracking tasks: `arm_track` and `arm_track_workspace`.

A reach task that follows a plan: `config.py` (the `track` settings and the
family's config), `bank.py` (banks of planned scenes and what the task reads
of a plan) and `env.py` (`ArmTrack`, and its plan part `Tracking`).
"""

from armjax.envs.track.config import TRACK_REWARD_SCALES, ArmTrackConfig, TrackConfig
from armjax.envs.track.env import ArmTrack, Tracking

__all__ = ["TRACK_REWARD_SCALES", "ArmTrack", "ArmTrackConfig", "TrackConfig", "Tracking"]
