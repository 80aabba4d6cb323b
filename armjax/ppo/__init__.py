"""Pure-functional PPO: `make_train(env, space, PPOConfig(...))`."""

from armjax.ppo.train import PPOConfig, Trainer, TrainState, make_train

__all__ = ["PPOConfig", "Trainer", "TrainState", "make_train"]
