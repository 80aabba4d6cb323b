"""Environment registry: `armjax.envs.make("arm_reach", **overrides)`."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

from armjax.envs.base import Env, PhysicsState, State
from armjax.envs.reach import ArmReach, ReachConfig

# name -> (config defaults, constructor)
_REGISTRY: dict[str, tuple[Callable[[], Any], Callable[[Any], Env]]] = {
    "arm_reach": (ReachConfig, ArmReach),
    "arm_reach_obstacles": (
        lambda: ReachConfig(min_obstacles=1, max_obstacles=3),
        ArmReach,
    ),
    # the obstacle task with the sim-to-real gap on: randomized dynamics,
    # 0-2 steps of action delay, action and observation noise; two stacked
    # frames let the policy see where its delayed commands are going
    "arm_reach_obstacles_robust": (
        lambda: ReachConfig(
            min_obstacles=1,
            max_obstacles=3,
            mass_scale=(0.8, 1.2),
            damping_scale=(0.5, 2.0),
            armature_scale=(0.5, 2.0),
            gain_scale=(0.8, 1.2),
            action_delay=(0, 2),
            action_noise=0.05,
            obs_noise={"qpos": 0.005, "qvel": 0.05, "target": 0.005, "obstacles": 0.005},
            history=2,
        ),
        ArmReach,
    ),
}


def names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def default_config(name: str) -> Any:
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; registered: {', '.join(_REGISTRY)}")
    return _REGISTRY[name][0]()


def make_config(name: str, **overrides: Any) -> Any:
    """The named environment's default config with `overrides` applied."""
    config = default_config(name)
    valid = {f.name for f in dataclasses.fields(config)}
    bad = sorted(set(overrides) - valid)
    if bad:
        raise ValueError(
            f"unknown option(s) {bad} for environment {name!r}; valid: {', '.join(sorted(valid))}"
        )
    for k, v in overrides.items():
        default = getattr(config, k)
        if isinstance(default, tuple) and isinstance(v, (list, tuple)):
            overrides[k] = tuple(v)
        elif k in ("reward_scales", "obs_noise"):
            overrides[k] = {**default, **dict(v)}
    return dataclasses.replace(config, **overrides)


def make(name: str, **overrides: Any) -> Env:
    """Builds a registered environment, e.g. `make("arm_reach", physics="mjx")`."""
    config = make_config(name, **overrides)
    return _REGISTRY[name][1](config)


__all__ = ["Env", "PhysicsState", "State", "ReachConfig", "ArmReach", "make", "make_config", "names", "default_config"]
