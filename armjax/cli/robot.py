"""What armjax reads off an arm: `python -m armjax robot [<name or path>] [--scene scene_reach]`.

    python -m armjax robot                      # the default arm (aubo_i5)
    python -m armjax robot panda                # a shipped arm (mjcf/<name>.urdf + .xml)
    python -m armjax robot path/to/arm.urdf     # your own: converted, its ACM computed (both cached)

Prints the joints and their limits, the link masses, the collision capsules,
the self-collision pairs checked, the reach, and whether `physics=chain`
simulates the arm; then `python train.py env=arm_reach robot=<the same>`
trains it. Exit code 2 with one line for a model that cannot be used.
"""

from __future__ import annotations

import argparse
import sys

from armjax import robots


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m armjax robot", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("robot", nargs="?", default=robots.DEFAULT,
                   help=f"a shipped arm ({', '.join(robots.shipped())}) or a .urdf / .xml path")
    p.add_argument("--scene", default="scene_reach", help="the task scene the arm is placed in")
    args = p.parse_args(argv)
    try:
        model = robots.scene_model(args.robot, args.scene)
        velocity = robots.velocity_limits(model)
        if velocity is None:
            raise ValueError(f"{args.robot} records no joint velocity limits: train it with "
                             "env.velocity_limits=[...] (rad/s, one per joint)")
        print(robots.report(args.robot, model, robots.acm(args.robot, model), velocity))
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
