"""Train a PPO policy: `python train.py env=arm_reach [group=option ...] [key=value ...]`.

Examples:
    python train.py env=arm_reach
    python train.py env=arm_reach physics=mjx ppo.num_envs=4096 seed=3 ppo.total_env_steps=2e7 run_name=foo
    python train.py resume=runs/foo [ppo.total_env_steps=3e7]    # continue (or extend) a run
    python train.py env=arm_reach --cfg                      # print the config it would run, and stop
Every setting and its default: armjax/config.py (TrainConfig). Presets:
armjax/configs (env, experiment, ppo, physics, curriculum; action_space
from armjax.spaces).
Exit codes: 0 done, 2 bad config or input, 3 diverged, 130 interrupted.
"""

from __future__ import annotations

import sys

import yaml

from armjax import config
from armjax.runner import Diverged, Finished, Interrupted, print_summary, train


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in args):
        print(__doc__)
        return 0
    try:
        cfg = config.compose([a for a in args if a != "--cfg"])
        if "--cfg" in args:
            print(yaml.safe_dump(config.to_dict(cfg), sort_keys=False), end="")
            return 0
        summary = train(cfg)
    except Finished as e:
        print(e)
        return 0
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Diverged as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    except Interrupted as e:
        print(e, file=sys.stderr)
        return 130
    print_summary(summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
