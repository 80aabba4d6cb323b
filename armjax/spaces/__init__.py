"""Action spaces: `armjax.spaces.make(name, env, **options)`."""

from __future__ import annotations

from typing import Any

from armjax.spaces.base import ActionSpace
from armjax.spaces.continuous import Continuous


def _continuous(env: Any, init_log_std: float = 0.0) -> ActionSpace:
    return Continuous(env.action_size, init_log_std=init_log_std)


SPACES = {"continuous": _continuous}


def make(name: str, env: Any, **options: Any) -> ActionSpace:
    if name not in SPACES:
        raise ValueError(f"unknown action_space {name!r}; choose one of {', '.join(SPACES)}")
    try:
        return SPACES[name](env, **options)
    except TypeError as e:
        raise ValueError(f"bad options {sorted(options)} for action_space {name!r}: {e}") from None


__all__ = ["ActionSpace", "Continuous", "SPACES", "make"]
