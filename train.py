"""Train a PPO policy: `python train.py env=arm_reach [group=option ...] [key=value ...]`.

The same as `python -m armjax train ...`; see armjax/cli/train.py.
"""

import sys

from armjax.cli.train import main

if __name__ == "__main__":
    sys.exit(main())
