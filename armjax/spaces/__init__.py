"""Action spaces: `armjax.spaces.make(name, env, **options)`.

=====================  ==============================================  =====================================
name                   family                                          options
=====================  ==============================================  =====================================
continuous             Gaussian, clipped to [-1, 1]                    init_log_std, state_std
continuous_tanh        Gaussian squashed by tanh (log-det corrected)   init_log_std, state_std
joint_steps            categorical: joint ±step or hold (13)           step (fraction of max joint step)
cartesian_steps        categorical: EE ±x/±y/±z or hold (7), DLS       step (m), damping
cartesian_continuous   Gaussian EE displacement (3), DLS, limits       step (m), damping, init_log_std, state_std
multi_discrete         K bins per joint, one trunk, nu heads           bins (odd, default 5)
flat_discrete          one head over all K^nu combinations             bins (odd, default 3)
different_encoders     K bins per joint, one MLP encoder per head      bins, hidden
separate               K bins per joint, one small policy per joint    bins, hidden
h_ppo                  hybrid type + independent arguments             cartesian_step, damping, hidden, init_log_std
autoregressive         hybrid, arguments conditioned on the type       cartesian_step, damping, hidden, init_log_std
separate_heads         hybrid, one argument head per type              cartesian_step, damping, hidden, init_log_std
=====================  ==============================================  =====================================
"""

from __future__ import annotations

import inspect
from typing import Any, Callable, Sequence

from armjax.spaces.base import ActionSpace
from armjax.spaces.cartesian import CartesianContinuous
from armjax.spaces.continuous import Continuous
from armjax.spaces.discrete import CartesianSteps, JointSteps
from armjax.spaces.hybrid import Hybrid
from armjax.spaces.multi_discrete import FlatDiscrete, MultiDiscrete


def _continuous(env: Any, init_log_std: float = 0.0, state_std: bool = False) -> ActionSpace:
    return Continuous(env.action_size, init_log_std=init_log_std, state_std=state_std)


def _continuous_tanh(env: Any, init_log_std: float = 0.0, state_std: bool = False) -> ActionSpace:
    return Continuous(env.action_size, init_log_std=init_log_std, squash="tanh", state_std=state_std)


def _joint_steps(env: Any, step: float = 1.0) -> ActionSpace:
    return JointSteps(env.action_size, step=step)


def _cartesian_steps(env: Any, step: float = 0.015, damping: float = 0.05) -> ActionSpace:
    return CartesianSteps(step=step, damping=damping)


def _cartesian_continuous(env: Any, step: float = 0.03, damping: float = 0.05, init_log_std: float = 0.0,
                          state_std: bool = False) -> ActionSpace:
    return CartesianContinuous(step=step, damping=damping, init_log_std=init_log_std, state_std=state_std)


def _multi(name: str) -> Callable[..., ActionSpace]:
    if name == "multi_discrete":

        def build(env: Any, bins: int = 5) -> ActionSpace:
            return MultiDiscrete(name, env.action_size, bins=bins)

    else:

        def build(env: Any, bins: int = 5, hidden: Sequence[int] = (32,)) -> ActionSpace:
            return MultiDiscrete(name, env.action_size, bins=bins, hidden=hidden, layout=env.observation_layout)

    return build


def _flat_discrete(env: Any, bins: int = 3) -> ActionSpace:
    return FlatDiscrete(env.action_size, bins=bins)


def _hybrid(variant: str) -> Callable[..., ActionSpace]:
    def build(
        env: Any,
        cartesian_step: float = 0.03,
        damping: float = 0.05,
        hidden: Sequence[int] = (32,),
        init_log_std: float = 0.0,
    ) -> ActionSpace:
        return Hybrid(variant, env.action_size, cartesian_step, damping, hidden, init_log_std)

    return build


SPACES: dict[str, Callable[..., ActionSpace]] = {
    "continuous": _continuous,
    "continuous_tanh": _continuous_tanh,
    "joint_steps": _joint_steps,
    "cartesian_steps": _cartesian_steps,
    "cartesian_continuous": _cartesian_continuous,
    "multi_discrete": _multi("multi_discrete"),
    "flat_discrete": _flat_discrete,
    "different_encoders": _multi("different_encoders"),
    "separate": _multi("separate"),
    "h_ppo": _hybrid("h_ppo"),
    "autoregressive": _hybrid("autoregressive"),
    "separate_heads": _hybrid("separate_heads"),
}


def options(name: str) -> tuple[str, ...]:
    """The keyword options `make(name, env, ...)` accepts."""
    if name not in SPACES:
        raise ValueError(f"unknown action_space {name!r}; choose one of {', '.join(SPACES)}")
    return tuple(inspect.signature(SPACES[name]).parameters)[1:]


def make(name: str, env: Any, **opts: Any) -> ActionSpace:
    valid = options(name)
    bad = sorted(set(opts) - set(valid))
    if bad:
        raise ValueError(
            f"option(s) {bad} do not apply to action_space {name!r}; "
            f"valid: {', '.join(valid) if valid else '(none)'}"
        )
    return SPACES[name](env, **opts)


__all__ = [
    "ActionSpace",
    "CartesianContinuous",
    "CartesianSteps",
    "Continuous",
    "FlatDiscrete",
    "Hybrid",
    "JointSteps",
    "MultiDiscrete",
    "SPACES",
    "make",
    "options",
]
