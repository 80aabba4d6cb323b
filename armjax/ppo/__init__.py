"""Pure-functional PPO: `make_train(env, space, PPOConfig(...))`."""

from armjax.ppo.config import PPOConfig
from armjax.ppo.train import Trainer, TrainState, make_train

__all__ = ["PPOConfig", "Trainer", "TrainState", "make_train"]
