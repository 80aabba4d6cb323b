"""Train a PPO policy: `python train.py env=arm_reach [group=option ...] [key=value ...]`.

Examples:
    python train.py env=arm_reach
    python train.py env=arm_reach physics=mjx ppo.num_envs=4096 seed=3 total_env_steps=2e7 run_name=foo
    python train.py resume=runs/foo
Every setting and its default: armjax/config.py. Presets: armjax/configs
(env, experiment, ppo, physics, curriculum; action_space from armjax.spaces).
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from armjax import config
from armjax.runner import print_summary, train


def _run(cfg: DictConfig) -> None:
    try:
        summary = train(cfg)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    print_summary(summary)


def main(argv: list[str] | None = None) -> int:
    """`python train.py <overrides>`: Hydra reads sys.argv, with the task's experiment preset added."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        config.check_overrides(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    config.register()
    sys.argv = [sys.argv[0]] + config.with_experiment(args)
    hydra.main(config_path=str(config.CONFIG_DIR), config_name="config", version_base=None)(_run)()
    return 0


if __name__ == "__main__":
    sys.exit(main())
