"""Environment registry: `armjax.envs.make("arm_reach", **overrides)`.

A task is a preset in `armjax/configs/env/<name>.yaml`: the changes it makes
to its family's config dataclass's defaults (a preset may build on another
through its `defaults` list, as in Hydra). Its `family` (default "reach")
picks the config dataclass and the environment class from `FAMILIES`.
`python train.py env=<name>` composes the same files, so the Python API and
the command line build the same task.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, NamedTuple

import yaml

from armjax import schema
from armjax.envs.base import Env, PhysicsState, State
from armjax.envs.migrate import FLAT_KEYS, nested, nested_run
from armjax.envs.reach import ArmReach, ReachConfig
from armjax.envs.track import ArmTrack, ArmTrackConfig

PRESET_DIR = Path(__file__).resolve().parents[1] / "configs" / "env"


class Family(NamedTuple):
    """A task family: its config dataclass and the environment built from it."""

    config: type
    env: Callable[[Any], Env]


FAMILIES: dict[str, Family] = {"reach": Family(ReachConfig, ArmReach), "track": Family(ArmTrackConfig, ArmTrack)}


def names() -> tuple[str, ...]:
    """The registered tasks: one per preset file."""
    return tuple(sorted(p.stem for p in PRESET_DIR.glob("*.yaml")))


def preset(name: str) -> dict:
    """The changes preset `name` makes to the defaults, its `defaults` list resolved."""
    path = PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown environment {name!r}; registered: {', '.join(names())}")
    doc = yaml.safe_load(path.read_text()) or {}
    entries = doc.pop("defaults", [])
    # as Hydra composes env=<name> (tests/test_config.py checks it does):
    # a preset's own values where its list has _self_, else after its defaults
    entries = entries if "_self_" in entries else [*entries, "_self_"]
    merged: dict = {}
    for entry in entries:
        if not isinstance(entry, str):
            raise ValueError(f"{path}: defaults entry {entry!r}; an env preset lists other env presets by name")
        merged = schema.merge(merged, doc if entry == "_self_" else preset(entry))
    return merged


def family(options: dict) -> Family:
    """The family a preset's (or a saved run's) env settings name."""
    name = options.get("family", ReachConfig.FAMILY)
    if name not in FAMILIES:
        raise ValueError(f"env.family={name!r}; choose one of {', '.join(FAMILIES)}")
    return FAMILIES[name]


def make_config(name: str, **overrides: Any) -> ReachConfig:
    """The named task's config with `overrides` over it (dict fields merge key by key)."""
    options = schema.merge(preset(name), overrides)
    return schema.build(family(options).config, options, f"environment {name!r}")


def make(name: str, **overrides: Any) -> Env:
    """Builds a registered environment, e.g. `make("arm_reach", physics="mjx")`."""
    return from_config(make_config(name, **overrides))


def from_config(config: ReachConfig) -> Env:
    """The environment of a built task config, of its family's class."""
    return family({"family": config.family}).env(config)


__all__ = ["FAMILIES", "FLAT_KEYS", "ArmReach", "ArmTrack", "ArmTrackConfig", "Env", "Family", "PhysicsState",
           "ReachConfig", "State", "family", "from_config", "make", "make_config", "names", "nested", "nested_run", "preset"]
