"""Difficulty stages advanced by rolling success, inside the compiled training loop.

A curriculum is a list of stages, each a partial set of the env's task
parameters (`ArmReach.default_task`: obstacle count range, obstacle size
scale, how far obstacles lie from the direct path, target range); whatever a
stage leaves out keeps the env config's value. The stage table is an array
indexed by a traced stage number, so advancing costs no recompilation. The
stage, its rolling success rate and its age live in the TrainState, so they
are checkpointed and a resumed run continues in the stage it was in.

Config group `curriculum` (armjax/configs/curriculum/*.yaml).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from armjax import schema


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    # each stage: task parameter -> value; empty: no curriculum
    stages: tuple[dict[str, Any], ...] = ()
    # advance when the bias-corrected moving average of the training success
    # rate (over ~`window` iterations) reaches `threshold` ...
    threshold: float = 0.9
    window: int = 10
    # ... and the stage has run at least this many iterations
    min_iterations: int = 10

    def __post_init__(self):
        schema.check(self, {"threshold": "(0, 1]", "window": ">= 1", "min_iterations": ">= 0"}, "curriculum.")

    @property
    def enabled(self) -> bool:
        return len(self.stages) > 0

    @property
    def num_stages(self) -> int:
        return len(self.stages)


@struct.dataclass
class CurriculumState:
    stage: jax.Array  # int32
    # exponential moving average of the success rate within this stage, and
    # the weight it has accumulated (for bias correction, as in Adam)
    average: jax.Array
    weight: jax.Array
    iterations: jax.Array  # int32, iterations spent in this stage

    @classmethod
    def zeros(cls) -> "CurriculumState":
        z = jnp.zeros((), jnp.float32)
        return cls(stage=jnp.zeros((), jnp.int32), average=z, weight=z, iterations=jnp.zeros((), jnp.int32))

    @property
    def rolling_success(self) -> jax.Array:
        return self.average / jnp.maximum(self.weight, 1e-8)


def stage_table(config: CurriculumConfig, default_task: dict[str, jax.Array]) -> dict[str, jax.Array]:
    """Task parameters per stage, (num_stages,) arrays, over the env's defaults."""
    for i, stage in enumerate(config.stages):
        bad = sorted(set(stage) - set(default_task))
        if bad:
            raise ValueError(
                f"curriculum stage {i}: unknown task parameter(s) {bad}; valid: {', '.join(default_task)}"
            )
    return {
        k: jnp.asarray([s.get(k, v) for s in config.stages], v.dtype) for k, v in default_task.items()
    }


def task_at(table: dict[str, jax.Array], stage: jax.Array, batch: int) -> dict[str, jax.Array]:
    """The task parameters of `stage`, broadcast to `batch` environments."""
    return {k: jnp.broadcast_to(v[stage], (batch,)) for k, v in table.items()}


def update(
    config: CurriculumConfig, state: CurriculumState, success_rate: jax.Array, episodes: jax.Array
) -> CurriculumState:
    """One iteration's success rate folded in; advance a stage if it is mastered."""
    alpha = 1.0 / config.window
    seen = episodes > 0  # an iteration in which no episode ended tells nothing
    average = jnp.where(seen, (1 - alpha) * state.average + alpha * success_rate, state.average)
    weight = jnp.where(seen, (1 - alpha) * state.weight + alpha, state.weight)
    iterations = state.iterations + 1
    rolling = average / jnp.maximum(weight, 1e-8)
    advance = (
        (state.stage < config.num_stages - 1)
        & (iterations >= config.min_iterations)
        & (weight > 0)
        & (rolling >= config.threshold)
    )
    zero = jnp.zeros((), jnp.float32)
    return CurriculumState(
        stage=state.stage + advance.astype(jnp.int32),
        average=jnp.where(advance, zero, average),
        weight=jnp.where(advance, zero, weight),
        iterations=jnp.where(advance, 0, iterations).astype(jnp.int32),
    )


def metrics(state: CurriculumState) -> dict[str, Any]:
    return {
        "curriculum/stage": state.stage.astype(jnp.float32),
        "curriculum/rolling_success": state.rolling_success,
    }


@dataclasses.dataclass(frozen=True)
class Schedule:
    """The hook the PPO core calls (`make_train(..., schedule=...)`): task
    parameters for the episodes about to start, and the schedule's state
    after an iteration's outcome. The core knows nothing of the task."""

    config: CurriculumConfig
    table: dict[str, jax.Array]  # task parameter -> (num_stages,) values

    def task(self, state: CurriculumState, batch: int) -> dict[str, jax.Array]:
        return task_at(self.table, state.stage, batch)

    def update(self, state: CurriculumState, summary: dict[str, jax.Array]) -> tuple[CurriculumState, dict]:
        """(next state, metrics of the stage this iteration ran at); `summary`
        is the iteration's pooled episode summary, so replicas advance together."""
        return update(self.config, state, summary["success_rate"], summary["episodes"]), metrics(state)


def schedule(config: CurriculumConfig | None, default_task: dict[str, jax.Array]) -> Schedule | None:
    """The hook for an enabled curriculum over an env's `default_task()`; None when off."""
    if config is None or not config.enabled:
        return None
    return Schedule(config, stage_table(config, default_task))
