"""Train a PPO policy: `python train.py env=arm_reach [group=option ...] [key=value ...]`.

Examples:
    python train.py env=arm_reach
    python train.py env=arm_reach physics=mjx ppo.num_envs=4096 seed=3 total_env_steps=2e7 run_name=foo
    python train.py resume=runs/foo
Config groups live in armjax/configs: env, ppo, physics, action_space.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

import armjax.resolvers  # noqa: F401 (registers the resolvers the configs use)


@hydra.main(config_path="armjax/configs", config_name="config", version_base=None)
def main(cfg: DictConfig) -> None:
    from armjax.run import print_summary, train

    try:
        summary = train(cfg)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    print_summary(summary)


if __name__ == "__main__":
    main()
