"""`PPOConfig`: every PPO setting and its one default, named as in cleanrl.

The defaults are the `arm_reach` recipe, chosen for wall-clock time to 98 %
success on a 2-core CPU, where the PPO update, not the physics, sets the
pace: 1024 envs × 16-step rollouts, 4 epochs × 8 minibatches, separate
64-64 tanh trunks; its preset adds `shuffle: strata`, which the other
presets take once their figures are measured with it. Experiment presets
(`armjax/configs/experiment`) change what a task needs. Pure Python, so the
command line reads it before JAX loads.
"""

from __future__ import annotations

import dataclasses
import math

from armjax import schema

RATIOS = ("joint", "per_head")
SHUFFLES = ("steps", "strata")  # armjax.ppo.train.DEALS; measured in benchmarks/results/choices.md
ACTIVATION_NAMES = ("tanh", "relu", "elu", "silu", "gelu")  # armjax.ppo.networks.ACTIVATIONS
# the allowed values of each numeric setting (armjax.schema.check)
LIMITS = {
    "num_envs": ">= 1", "rollout_length": ">= 1", "num_epochs": ">= 1", "num_minibatches": ">= 1",
    "learning_rate": "> 0", "gamma": "[0, 1]", "gae_lambda": "[0, 1]", "clip_eps": "> 0", "value_clip_eps": "> 0",
    "value_coef": ">= 0", "entropy_coef": ">= 0", "max_grad_norm": "> 0", "max_reset_fraction": "(0, 1]",
    "total_env_steps": "> 0",
}


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    num_envs: int = 1024
    rollout_length: int = 16
    num_epochs: int = 4
    num_minibatches: int = 8
    learning_rate: float = 1e-3
    anneal_lr: bool = False
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    value_clip_eps: float | None = None
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    shared_trunk: bool = False
    normalize_observations: bool = True
    normalize_advantages: bool = True
    reward_scaling: bool = False
    bootstrap_truncation: bool = True
    # fresh episodes are drawn for at most this fraction of envs per step;
    # more at once (e.g. synchronized time limits) take the full path, which
    # costs a reset of every env (a trained obstacle policy ends ~6% a step)
    max_reset_fraction: float = 1 / 8
    ratio: str = "joint"
    # minibatches of env steps dealt at random ("steps"), or stratified by
    # time ("strata": E / M envs at every step; one sort of num_envs keys an
    # epoch instead of two of every step's, which XLA:CPU sorts slowly)
    shuffle: str = "steps"
    # float: the command line writes it as 3e5; one default, read by `train.py` too
    total_env_steps: float = 1.5e6

    def __post_init__(self):
        schema.check(self, LIMITS, "ppo.")
        if any(not isinstance(h, int) or isinstance(h, bool) or h < 1 for h in self.hidden):
            raise ValueError(f"ppo.hidden={list(self.hidden)}: layer widths must be integers >= 1")
        if self.activation not in ACTIVATION_NAMES:
            raise ValueError(f"ppo.activation={self.activation!r}; choose one of {', '.join(ACTIVATION_NAMES)}")
        if self.ratio not in RATIOS:
            raise ValueError(f"ppo.ratio={self.ratio!r}; choose one of {RATIOS}")
        if self.shuffle not in SHUFFLES:
            raise ValueError(f"ppo.shuffle={self.shuffle!r}; choose one of {SHUFFLES}")
        if self.shuffle != "steps" and self.num_envs % self.num_minibatches:
            raise ValueError(f"ppo.shuffle={self.shuffle} deals envs evenly into minibatches: num_envs = {self.num_envs} "
                             f"is not divisible by num_minibatches = {self.num_minibatches}")
        batch = self.num_envs * self.rollout_length
        if batch % self.num_minibatches:
            raise ValueError(
                f"num_envs × rollout_length = {batch} is not divisible by "
                f"num_minibatches = {self.num_minibatches}"
            )

    @property
    def steps_per_iteration(self) -> int:
        return self.num_envs * self.rollout_length

    @property
    def num_iterations(self) -> int:
        return max(1, math.ceil(self.total_env_steps / self.steps_per_iteration))
