"""Settings dataclasses built from plain dicts (YAML, Hydra, keyword options).

The dataclasses (`ReachConfig`, `PPOConfig`, `CurriculumConfig`, ...) are the
schema: they hold every setting's one default. YAML presets and command-line
overrides are plain nested dicts of changes; `build` turns such a dict into
the dataclass, naming any unknown key together with the valid ones, and
`merge` layers one dict of changes over another as Hydra does (nested dicts
merge key by key, everything else is replaced).

Pure Python: the lowest layer, imported by everything that reads settings.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, TypeVar

T = TypeVar("T")


def merge(base: dict, changes: dict) -> dict:
    """`base` with `changes` over it; nested dicts merge key by key."""
    out = dict(base)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def check_keys(cls: type, options: dict, where: str) -> None:
    """One clear error for keys of `options` that `cls` has no field for."""
    valid = [f.name for f in dataclasses.fields(cls)]
    bad = sorted(set(options) - set(valid))
    if bad:
        raise ValueError(f"unknown {where} option(s) {bad}; valid: {', '.join(valid)}")


def _tuples(value: Any, hint: Any) -> Any:
    """Lists (from YAML) as tuples where the field's type is a tuple."""
    if isinstance(value, (list, tuple)) and _is_tuple(hint):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        inner = typing.get_args(args[0]) if args and typing.get_origin(args[0]) is tuple else ()
        if inner and inner[-1] is not Ellipsis and len(inner) == len(value):
            return tuple(_tuples(v, h) for v, h in zip(value, inner))
        return tuple(_tuples(v, inner[0]) if inner else v for v in value)
    if isinstance(value, dict):
        return dict(value)
    return value


def _is_tuple(hint: Any) -> bool:
    if typing.get_origin(hint) is tuple:
        return True
    return any(typing.get_origin(a) is tuple for a in typing.get_args(hint))


def build(cls: type[T], options: dict, where: str) -> T:
    """`cls` from its defaults with `options` over them (dict fields merge
    key by key, so `{"reward_scales": {"success": 5}}` changes one scale)."""
    check_keys(cls, options, where)
    hints = typing.get_type_hints(cls)
    defaults = cls()
    values = {}
    for k, v in options.items():
        default = getattr(defaults, k)
        if isinstance(default, dict) and isinstance(v, dict):
            v = merge(default, v)
        values[k] = _tuples(v, hints[k])
    return dataclasses.replace(defaults, **values)


def as_dict(config: Any) -> dict:
    """A settings dataclass as plain containers (tuples as lists), for YAML."""

    def plain(x: Any) -> Any:
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        if isinstance(x, dict):
            return {k: plain(v) for k, v in x.items()}
        return x

    return {f.name: plain(getattr(config, f.name)) for f in dataclasses.fields(config)}
