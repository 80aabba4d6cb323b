"""Run configs written in an older layout, in today's (`nested_run`).

Two layouts changed: the run's length moved from the top level to
`ppo.total_env_steps`, and the physics settings, once a `physics` node that
`env` copied, are `env.physics` and `env.constraints` alone.

A run directory's `config.yaml` may hold the env settings flat (every
setting at `env.<key>`, e.g. `env.min_obstacles`, `env.track_bank`); the
config dataclasses group them by the part that reads them
(`env.obstacles.min_count`, `env.track.bank`). `FLAT_KEYS` maps each flat
key to its place; `nested` applies it, and leaves a grouped config as it is.
Such a config's family is "track" where it names a bank, else "reach"
(whose config has no `track` group: without a bank those settings did
nothing, and are dropped, with the tracking terms' scales).
"""

from __future__ import annotations

from typing import Any

FLAT_KEYS: dict[str, str] = {
    "success_radius": "success.radius",
    "success_mode": "success.mode",
    "settle_speed": "success.settle_speed",
    "settle_steps": "success.settle_steps",
    "min_obstacles": "obstacles.min_count",
    "max_obstacles": "obstacles.max_count",
    "obstacle_radius": "obstacles.radius",
    "obstacle_half_length": "obstacles.half_length",
    "capsule_probability": "obstacles.capsule_probability",
    "obstacle_path_offset": "obstacles.path_offset",
    "obstacle_path_span": "obstacles.path_span",
    "obstacle_candidates": "obstacles.candidates",
    "link_clearance_obs": "obstacles.link_clearance_obs",
    "proximity_margin": "obstacles.proximity_margin",
    "obstacle_margin": "pose_margin",
    "self_collision": "self_collision.enabled",
    "acm": "self_collision.acm",
    "self_margin": "self_collision.margin",
    "self_clearance_obs": "self_collision.clearance_obs",
    "self_proximity_margin": "self_collision.proximity_margin",
    "self_guard": "self_collision.guard",
    "mass_scale": "robust.mass_scale",
    "damping_scale": "robust.damping_scale",
    "armature_scale": "robust.armature_scale",
    "gain_scale": "robust.gain_scale",
    "action_delay": "robust.action_delay",
    "action_noise": "robust.action_noise",
    "obs_noise": "robust.obs_noise",
    "history": "robust.history",
    "track_bank": "track.bank",
    "track_lookahead": "track.lookahead",
    "track_feedforward": "track.feedforward",
    "track_fade": "track.fade",
    "track_residual": "track.residual",
}
_TRACK_TERMS = ("tracking", "progress")


def is_flat(env: dict) -> bool:
    """Whether `env` holds its settings flat (`self_collision` is a group
    there, a switch in the flat layout)."""
    return any(k in env for k in FLAT_KEYS if k != "self_collision") or isinstance(env.get("self_collision"), bool)


def nested(env: dict) -> dict:
    """`env`'s settings in the grouped layout (a copy; `env` itself if grouped)."""
    if not is_flat(env):
        return env
    family = "track" if env.get("track_bank") else "reach"
    out: dict[str, Any] = {"family": family} if "family" not in env else {}
    for key, value in env.items():
        group, _, leaf = FLAT_KEYS.get(key, key).rpartition(".")
        if group == "track" and family != "track":
            continue
        if key == "reward_scales" and family != "track":
            value = {k: v for k, v in value.items() if k not in _TRACK_TERMS}
        (out.setdefault(group, {}) if group else out)[leaf] = value
    return out


def nested_run(cfg: dict) -> dict:
    """A whole run config in today's layout: its env settings grouped
    (`nested`), the run's length at `ppo.total_env_steps` and the physics
    settings only in `env` (where such a config holds them too)."""
    cfg = dict(cfg)
    env = cfg.get("env")
    if isinstance(env, dict) and is_flat(env):
        cfg["env"] = nested(env)
    cfg.pop("physics", None)
    if "total_env_steps" in cfg:
        cfg["ppo"] = {**cfg.get("ppo", {}), "total_env_steps": cfg.pop("total_env_steps")}
    return cfg
