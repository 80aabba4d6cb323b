"""Train a PPO policy: `python train.py env=arm_reach [group=option ...] [key=value ...]`.

Examples:
    python train.py env=arm_reach
    python train.py env=arm_reach physics=mjx ppo.num_envs=4096 seed=3 ppo.total_env_steps=2e7 run_name=foo
    python train.py resume=runs/foo [ppo.total_env_steps=3e7]    # continue (or extend) a run
    python train.py env=arm_reach --cfg job                  # print the config it would run, and stop
    python train.py -m env=arm_reach seed=0,1,2 ppo.learning_rate=1e-3,3e-4    # a sweep: one run each
    python train.py -m hydra/launcher=submitit_slurm ...      # the same sweep as Slurm jobs
Every setting and its default: armjax/config.py (TrainConfig). Presets:
armjax/configs (env, experiment, ppo, physics, curriculum; action_space
from armjax.spaces). Sweeps (-m, --multirun) go through Hydra's sweeper and
launcher: runs/<sweep>/<job>-<swept values>/ each, and runs/<sweep>/summary.md
(and .csv) with every run's held-out evaluation at the end; see
docs/cluster.md.
SIGINT (Ctrl-C), SIGTERM and SIGUSR1 finish the chunk in flight, checkpoint
and stop; a second one stops at once.
Exit codes: 0 done, 2 bad config or input, 3 diverged, 74 a write failed
(full disk, read-only, quota), 75 the run directory is in use by another
process, 128+N stopped by signal N (130 Ctrl-C, 143 SIGTERM, 138 SIGUSR1).
Set ARMJAX_DEBUG=1 for the traceback behind a one-line error.
"""

from __future__ import annotations

import os
import sys
import threading
import traceback

import yaml

from armjax import config, sweep
from armjax.rundir import RunDirLocked
from armjax.runner import Diverged, Finished, Interrupted, WriteFailed, print_summary, train

EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_WRITE_FAILED, EXIT_IN_USE = 2, 3, 74, 75
MULTIRUN = ("-m", "--multirun")
_CFG = ("--cfg", "-c")
_CFG_KINDS = ("job", "hydra", "all")


def split_flags(args: list[str]) -> tuple[list[str], set[str], str | None]:
    """(overrides, flags, --cfg's kind or None) of Hydra's command line:
    `-m`/`--multirun`, `--cfg [job|hydra|all]` (`-c`), `-h`/`--help`; any
    other flag is an error."""
    overrides, flags, cfg = [], set(), None
    i = 0
    while i < len(args):
        a = args[i]
        if a in _CFG:
            cfg = "job"
            if i + 1 < len(args) and args[i + 1] in _CFG_KINDS:
                cfg, i = args[i + 1], i + 1
        elif a.startswith("--cfg="):
            cfg = a.split("=", 1)[1]
        elif a in MULTIRUN or a in ("-h", "--help"):
            flags.add(a.lstrip("-")[:1])  # "m" or "h"
        elif a.startswith("-"):
            raise ValueError(f"{a}: unknown flag; train.py takes -m/--multirun, --cfg job and --help "
                             f"besides key=value overrides")
        else:
            overrides.append(a)
        i += 1
    if cfg is not None and cfg not in _CFG_KINDS:
        raise ValueError(f"--cfg {cfg}: choose one of {', '.join(_CFG_KINDS)}")
    return overrides, flags, cfg


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        overrides, flags, cfg_kind = split_flags(args)
        if "h" in flags:
            print(__doc__)
            return 0
        if "m" in flags:
            return sweep.main(overrides, print_config=cfg_kind)
        if cfg_kind == "hydra":
            raise ValueError("--cfg hydra: a single run has no Hydra runtime config; use --cfg job "
                             "(or -m --cfg hydra for a sweep's)")
        cfg = config.compose(overrides)
        if cfg_kind is not None:
            print(yaml.safe_dump(config.to_dict(cfg), sort_keys=False), end="")
            return 0
        summary = train(cfg)
    except Finished as e:
        print(e)
        return 0
    except BaseException as e:  # noqa: BLE001 - mapped to one line and an exit code, or raised
        return report(e)
    print_summary(summary)
    return 0


def report(e: BaseException) -> int:
    """An error as one line on stderr and its exit code; anything else raises."""
    if isinstance(e, (ValueError, FileNotFoundError, FileExistsError)):
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if isinstance(e, Diverged):
        print(f"error: {e}", file=sys.stderr)
        return EXIT_DIVERGED
    if isinstance(e, Interrupted):
        print(e, file=sys.stderr)
        return e.exit_code
    if isinstance(e, RunDirLocked):
        print(f"error: {e}", file=sys.stderr)
        return EXIT_IN_USE
    if isinstance(e, WriteFailed):
        if os.environ.get("ARMJAX_DEBUG") == "1":
            traceback.print_exception(e)
        else:
            # TensorBoard's writer thread and its exit hook retry the write
            # the disk refused, each printing a traceback: the line below says it all
            threading.excepthook = lambda args: None
            sys.unraisablehook = lambda unraisable: None
        print(f"error: {e}", file=sys.stderr)
        return EXIT_WRITE_FAILED
    raise e


if __name__ == "__main__":
    sys.exit(main())
