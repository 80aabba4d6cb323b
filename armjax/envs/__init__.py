"""Environment registry: `armjax.envs.make("arm_reach", **overrides)`.

A task is a preset in `armjax/configs/env/<name>.yaml`: the changes it makes
to its config dataclass's defaults (a preset may build on another through
its `defaults` list, as in Hydra). `python train.py env=<name>` composes the
same files, so the Python API and the command line build the same task.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import yaml

from armjax import schema
from armjax.envs.base import Env, PhysicsState, State
from armjax.envs.reach import ArmReach, ReachConfig

PRESET_DIR = Path(__file__).resolve().parents[1] / "configs" / "env"
# task family -> (config dataclass, environment); every preset is a reach task
FAMILIES: dict[str, tuple[type, Callable[[Any], Env]]] = {"reach": (ReachConfig, ArmReach)}


def names() -> tuple[str, ...]:
    """The registered tasks: one per preset file."""
    return tuple(sorted(p.stem for p in PRESET_DIR.glob("*.yaml")))


def preset(name: str) -> dict:
    """The changes preset `name` makes to the defaults, its `defaults` list resolved."""
    path = PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown environment {name!r}; registered: {', '.join(names())}")
    doc = yaml.safe_load(path.read_text()) or {}
    base: dict = {}
    for entry in doc.pop("defaults", []):
        if entry != "_self_":
            base = schema.merge(base, preset(entry))
    return schema.merge(base, doc)


def make_config(name: str, **overrides: Any) -> ReachConfig:
    """The named task's config with `overrides` over it (dict fields merge key by key)."""
    options = schema.merge(preset(name), overrides)
    return schema.build(FAMILIES["reach"][0], options, f"environment {name!r}")


def make(name: str, **overrides: Any) -> Env:
    """Builds a registered environment, e.g. `make("arm_reach", physics="mjx")`."""
    return FAMILIES["reach"][1](make_config(name, **overrides))


__all__ = ["ArmReach", "Env", "PhysicsState", "ReachConfig", "State", "make", "make_config", "names", "preset"]
