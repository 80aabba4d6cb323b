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
import math
import types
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
        raise ValueError(f"unknown {where + ' ' if where else ''}option(s) {bad}; valid: {', '.join(valid)}")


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
    """`cls` from its defaults with `options` over them, constructed once
    (dict fields merge key by key, so `{"reward_scales": {"success": 5}}`
    changes one scale; a dataclass field takes a dict of its own fields'
    changes the same way)."""
    check_keys(cls, options, where)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    return cls(**{k: _value(fields[k], hints[k], v, f"{where} {k}".strip()) for k, v in options.items()})


def over(config: T, options: dict, where: str) -> T:
    """`config` (a dataclass instance) with `options` over it, as `build` lays them over the defaults."""
    cls = type(config)
    check_keys(cls, options, where)
    hints = typing.get_type_hints(cls)
    values = {}
    for k, v in options.items():
        current = getattr(config, k)
        if dataclasses.is_dataclass(current) and isinstance(v, dict):
            values[k] = over(current, v, f"{where} {k}".strip())
        else:
            values[k] = _tuples(merge(current, v) if isinstance(current, dict) and isinstance(v, dict) else v,
                                hints[k])
    return dataclasses.replace(config, **values)


def _value(field: dataclasses.Field, hint: Any, value: Any, where: str) -> Any:
    """A field's value from its option: a dict builds a dataclass field's
    type and merges over a dict field's default."""
    if not isinstance(value, dict):
        return _tuples(value, hint)
    if dataclasses.is_dataclass(field.default):
        return over(field.default, value, where)
    kind = next((h for h in (hint, *typing.get_args(hint)) if dataclasses.is_dataclass(h)), None)
    if kind is not None:
        return build(kind, value, where)
    default = field.default_factory() if field.default_factory is not dataclasses.MISSING else field.default
    return merge(default, value) if isinstance(default, dict) else dict(value)


def as_dict(config: Any) -> dict:
    """A settings dataclass as plain containers (tuples as lists), for YAML."""

    def plain(x: Any) -> Any:
        if dataclasses.is_dataclass(x):
            return as_dict(x)
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        if isinstance(x, dict):
            return {k: plain(v) for k, v in x.items()}
        return x

    return {f.name: plain(getattr(config, f.name)) for f in dataclasses.fields(config)}


def _kind(hint: Any) -> type | None:
    """The scalar type a field's hint asks for (int, float, bool, str), if any."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and len(args) == 1:
        hint = args[0]
    return hint if hint in (int, float, bool, str) else None


def _type_error(value: Any, kind: type) -> str | None:
    if kind is bool:
        return None if isinstance(value, bool) else "must be true or false"
    if kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
        return None if ok else "must be an integer"
    if kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        return None if ok else "must be a number"
    return None if isinstance(value, str) else "must be a string"


def _range_error(value: float, rule: str) -> str | None:
    """`rule`: "> 0", ">= 1", "[0, 1]", "(0, 1]", ... (finite is implied for numbers)."""
    if isinstance(value, float) and not math.isfinite(value):
        return f"must be finite, {rule}"
    if rule[0] in "[(":
        lo, hi = (float(x) for x in rule[1:-1].split(","))
        ok = (lo <= value if rule[0] == "[" else lo < value) and (value <= hi if rule[-1] == "]" else value < hi)
    else:
        op, bound = rule.split()
        ok = {">": value > float(bound), ">=": value >= float(bound), "<": value < float(bound),
              "<=": value <= float(bound)}[op]
    return None if ok else f"must be {rule}"


def check(config: Any, limits: dict[str, str], prefix: str) -> None:
    """One clear error for the first field of `config` of the wrong type or
    outside its rule in `limits`: `"ppo.num_envs=0: must be >= 1"`."""
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        value, kind = getattr(config, f.name), _kind(hints[f.name])
        # None: unset optional; "${...}": an interpolation the config schema resolves later
        if value is None or kind is None or (isinstance(value, str) and value.startswith("${")):
            continue
        problem = _type_error(value, kind)
        if problem is None and f.name in limits:
            problem = _range_error(value, limits[f.name])
        if problem is not None:
            raise ValueError(f"{prefix}{f.name}={value!r}: {problem}")
