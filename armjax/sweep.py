"""Sweeps: `python train.py -m env=arm_reach seed=0,1,2 ppo.learning_rate=1e-3,3e-4`.

The command line goes to Hydra as it is: its override grammar and sweeper
expand the grid (`a,b`, `range(...)`, `choice(...)`, ...) and its launcher
runs the jobs: the basic launcher one after another in this process,
`hydra/launcher=submitit_slurm` as a Slurm job array (the
hydra-submitit-launcher extra), `hydra/sweeper=optuna` a search. Every job
is validated before the first starts, so a bad value anywhere in the grid
is one line and exit 2 with nothing written.

    runs/<sweep>/                 run_name=<sweep>, else <env>-sweep-<date>-<time>
        multirun.yaml             Hydra's record of the sweep
        <n>-<swept values>/       one run directory per job (n: Hydra's job number)
        summary.md, summary.csv   each run's status and held-out evaluation

Names cannot collide: the sweep's directory is claimed by creating it (a
second sweep started in the same second gets `-2`), and job numbers are
unique within it. Running the same sweep again (`run_name=<sweep>`)
continues it: finished runs are kept, interrupted ones resume from their
newest checkpoint, which is also what a requeued Slurm job does.
"""

from __future__ import annotations

import contextlib
import csv
import datetime
import io
import json
import math
import os
import re
import sys
from pathlib import Path
from typing import Any, Iterator

import yaml
from hydra import initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra.errors import HydraException, MissingConfigException, OverrideParseException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from armjax import config, rundir, runner

BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"
_PLACEMENT = ("runs_dir", "run_name")  # the sweep sets each job's
_SWEEP_PID: int | None = None  # the process that launched the sweep (jobs of the basic launcher run in it)


class Abort(BaseException):
    """Ends the whole sweep from inside a job (a stop signal, a full disk):
    a BaseException, so Hydra's job runner, which records a job's
    Exception and moves on to the next job, lets it through."""

    def __init__(self, error: BaseException):
        super().__init__(str(error))
        self.error = error


def parse(args: list[str]) -> tuple[list[Override], list[Override]]:
    """(Hydra's own overrides, the run's), parsed by Hydra's grammar; a
    malformed one raises ValueError in one line."""
    try:
        parsed = OverridesParser.create().parse_overrides(args)
    except OverrideParseException as e:
        why = str(e.message or "not valid").splitlines()[0]
        raise ValueError(f"{e.override}: not a valid override ({why}); quote a value with brackets, braces "
                         "or spaces whole, e.g. 'ppo.hidden=[64,64]'") from None
    return [o for o in parsed if o.is_hydra_override()], [o for o in parsed if not o.is_hydra_override()]


def expand(task: list[Override]) -> list[list[str]]:
    """Every job's overrides, in Hydra's order (its basic sweeper's expansion)."""
    try:
        return BasicSweeper.split_arguments(task, None)[0]
    except HydraException as e:
        raise ValueError(f"{e}; a search over ranges or intervals needs a sweeper that samples them, "
                         "e.g. hydra/sweeper=optuna") from None


def _basic(hydra: list[Override]) -> bool:
    return not any(o.key_or_group == "hydra/sweeper" and o.value() != "basic" for o in hydra)


def swept_keys(task: list[Override]) -> list[str]:
    return [o.key_or_group for o in task if o.is_sweep_override()]


def main(args: list[str], print_config: str | None = None) -> int:
    """`python train.py -m ...`: validates every job, runs the sweep through
    Hydra, writes the summary; the exit code of its worst run."""
    global _SWEEP_PID
    hydra, task = parse(args)
    keys = swept_keys(task)
    if set(keys) & set(_PLACEMENT) or any(o.key_or_group == "resume" for o in task):
        raise ValueError("a sweep places its runs itself: runs_dir= and run_name= name the sweep (one value "
                         "each), and resume= applies to one run; rerun the sweep with its run_name to continue it")
    fixed = [o.input_line for o in task if not o.is_sweep_override()]
    jobs = expand(task) if _basic(hydra) else [fixed]
    cfgs = [config.compose(job) for job in jobs]  # the whole grid checked before anything runs
    if print_config == "job":
        for n, (job, cfg) in enumerate(zip(jobs, cfgs)):
            print(f"# job {n}: {' '.join(job)}\n" + yaml.safe_dump(config.to_dict(cfg), sort_keys=False))
        return 0
    overrides = [o.input_line for o in hydra] + [o.input_line for o in task]
    if print_config is not None:  # hydra / all: Hydra's side, the launcher's settings among them
        print(OmegaConf.to_yaml(_hydra_config(overrides, cfgs[0], print_config == "all")), end="")
        return 0
    first = cfgs[0]
    name = first.run_name or f"{first.env.name}-sweep-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    sweep_dir, _ = rundir.claim(Path(first.runs_dir), name, fixed=first.run_name is not None)
    sweep_dir = sweep_dir.resolve()
    what = f"{len(jobs)} runs" if _basic(hydra) else "a search"
    print(f"sweep: {what} in {sweep_dir}", file=sys.stderr)
    _SWEEP_PID = os.getpid()
    placed = [f"hydra.sweep.dir={_quote(str(sweep_dir))}", "hydra.sweep.subdir=.",
              "hydra.job.config.override_dirname.exclude_keys=["
              + ",".join(_quote(o.key_or_group) for o in task if not o.is_sweep_override()) + "]"]
    try:
        returns = _multirun(overrides + placed, first)
    except Abort as e:
        write_summary(sweep_dir, {})
        print(f"sweep stopped; the same command with run_name={sweep_dir.name} runs_dir={sweep_dir.parent} "
              "continues it", file=sys.stderr)
        raise e.error from None
    records = {r["run_dir"]: r for batch in returns or [] for j in batch
               if isinstance(r := j.return_value, dict)}
    rows = write_summary(sweep_dir, records)
    print(markdown(rows))
    print(f"summary: {sweep_dir / 'summary.md'} and summary.csv", file=sys.stderr)
    return max((r["exit_code"] for r in rows), default=0)


def _quote(text: str) -> str:
    return "'" + text.replace("\\", "\\\\").replace("'", "\\'") + "'"


@contextlib.contextmanager
def _hydra(cfg: config.TrainConfig) -> Iterator[Any]:
    """Hydra initialised on armjax's configs, the schema registered for the
    sweep's task family (every job composes with it); its errors as one line."""
    config.register(type(cfg.env))
    try:
        with initialize_config_dir(config_dir=str(config.CONFIG_DIR), version_base=None, job_name="armjax"):
            yield GlobalHydra.instance().hydra
    except MissingConfigException as e:
        missing = e.missing_cfg_file or str(e)
        extra = " (pip install 'armjax[cluster]')" if "launcher" in missing or "sweeper" in missing else ""
        raise ValueError(f"{missing}: no such Hydra config{extra}") from None


def _multirun(overrides: list[str], first: config.TrainConfig) -> Any:
    with _hydra(first) as hydra:
        return hydra.multirun(config_name="config", task_function=run_job, overrides=overrides)


def _hydra_config(overrides: list[str], first: config.TrainConfig, everything: bool) -> DictConfig:
    with _hydra(first) as hydra:
        cfg = hydra.compose_config(config_name="config", overrides=overrides, run_mode=RunMode.MULTIRUN,
                                   with_log_configuration=False)
    return cfg if everything else OmegaConf.create({"hydra": OmegaConf.to_container(cfg.hydra)})


@contextlib.contextmanager
def _global_hydra_free() -> Iterator[None]:
    """`config.compose` initialises Hydra itself; inside a job Hydra is
    initialised already (the launcher's), so it is set aside meanwhile."""
    held = GlobalHydra.instance().hydra
    GlobalHydra.instance().clear()
    try:
        yield
    finally:
        gh = GlobalHydra.instance()  # compose restores a copy of the instance it found
        gh.clear()
        if held is not None:
            gh.initialize(held)


def job_name(num: int, swept: str) -> str:
    """`<n>-<swept values>`, e.g. `3-ppo.learning_rate=3e-4,seed=1`: unique
    by its number, readable by the rest (made safe for a file name)."""
    tail = re.sub(r"[^\w.,=+-]", "_", swept)[:100]
    return f"{num}-{tail}" if tail else str(num)


def run_job(task_cfg: DictConfig) -> dict | float:
    """Hydra's task function: one run of the sweep, started or continued.

    Returns the run's record (status, run directory, summary) for the
    summary table, or for a sampling sweeper (optuna) the objective it
    maximises: the held-out deterministic success rate."""
    hc = HydraConfig.get()
    sweep_dir = Path(hc.sweep.dir)
    run_dir = sweep_dir / job_name(int(hc.job.num), str(hc.job.override_dirname))
    overrides = [o for o in hc.overrides.task if o.split("=", 1)[0].lstrip("+~") not in _PLACEMENT]
    with _global_hydra_free():
        if (run_dir / "config.yaml").exists():  # an earlier attempt of this job: continue it
            cont = [o for o in overrides if o.split("=", 1)[0] in config.RESUME_KEYS]
            cfg = config.compose([f"resume={run_dir}", *cont])
        else:
            cfg = config.compose([*overrides, f"runs_dir={_quote(str(sweep_dir))}",
                                  f"run_name={_quote(run_dir.name)}"])
    print(f"[job {hc.job.num}] {hc.job.override_dirname or '(no swept values)'} -> {run_dir}", file=sys.stderr)
    record = _train(cfg, run_dir, str(hc.job.override_dirname))
    if hc.sweeper._target_ != BASIC_SWEEPER:
        return objective(record)
    return record


def _train(cfg: config.TrainConfig, run_dir: Path, swept: str) -> dict:
    """Trains one job; its record. A stop signal or a write failure in the
    sweep's own process ends the sweep (Abort); elsewhere (a Slurm job) it
    ends that job, recorded."""
    status, code = "done", 0
    try:
        runner.train(cfg)
    except runner.Finished:
        pass  # trained by an earlier attempt
    except runner.Diverged as e:
        status, code = "diverged", 3
        print(f"error: {e}", file=sys.stderr)
    except rundir.RunDirLocked as e:
        status, code = "in use by another process", 75
        print(f"error: {e}", file=sys.stderr)
    except (runner.Interrupted, runner.WriteFailed) as e:
        if os.getpid() == _SWEEP_PID:
            raise Abort(e) from None
        status = "interrupted" if isinstance(e, runner.Interrupted) else "write failed"
        code = e.exit_code if isinstance(e, runner.Interrupted) else 74
        print(e, file=sys.stderr)
    return {"run_dir": str(run_dir), "swept": swept, "status": status, "exit_code": code}


def objective(record: dict) -> float:
    """What a sampling sweeper maximises: the held-out deterministic success
    rate (the last training success rate without an evaluation); NaN for a
    run that did not finish."""
    summary = _read_summary(Path(record["run_dir"]))
    if summary is None or record["status"] != "done":
        return math.nan
    ev = summary.get("eval")
    return float(ev["deterministic"]["success_rate"] if ev else summary.get("final_training_success") or 0.0)


def _read_summary(run_dir: Path) -> dict | None:
    try:
        return json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None


COLUMNS = ("job", "swept", "status", "success", "collisions", "final_dist_cm", "stochastic_success",
           "training_success", "env_steps", "train_s", "run_dir")


def _row(run_dir: Path, record: dict | None) -> dict:
    summary = _read_summary(run_dir)
    num, _, swept = run_dir.name.partition("-")
    status = record["status"] if record else ("done" if summary else "incomplete")
    code = record["exit_code"] if record else (0 if summary else 1)
    row = {"job": int(num), "swept": record["swept"] if record else swept, "status": status, "exit_code": code,
           "run_dir": str(run_dir)}
    ev = (summary or {}).get("eval") or {}
    det, sto = ev.get("deterministic") or {}, ev.get("stochastic") or {}
    dist = det.get("final_distance_mean")
    row.update(success=det.get("success_rate"), collisions=det.get("collision_rate"),
               final_dist_cm=None if dist is None else dist * 100, stochastic_success=sto.get("success_rate"),
               training_success=(summary or {}).get("final_training_success"),
               env_steps=(summary or {}).get("env_steps"), train_s=(summary or {}).get("train_s"))
    return row


def write_summary(sweep_dir: Path, records: dict[str, dict]) -> list[dict]:
    """summary.md and summary.csv: one row per run directory of the sweep
    (this attempt's and earlier ones'), in job order."""
    dirs = [p for p in sweep_dir.iterdir() if p.is_dir() and re.match(r"^\d+(-|$)", p.name)]
    rows = sorted((_row(p, records.get(str(p))) for p in dirs), key=lambda r: r["job"])
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    rundir.write_atomic(sweep_dir / "summary.csv", out.getvalue())
    rundir.write_atomic(sweep_dir / "summary.md", markdown(rows) + "\n")
    return rows


def _cell(key: str, value: Any) -> str:
    if value is None:
        return "-"
    if key in ("success", "collisions", "stochastic_success", "training_success"):
        return f"{value:.1%}"
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def markdown(rows: list[dict]) -> str:
    """The summary as a markdown table (success and collisions: the held-out
    deterministic evaluation; `-` where a run has none)."""
    head = [c for c in COLUMNS if c != "run_dir"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(_cell(c, r.get(c)) for c in head) + " |" for r in rows]
    return "\n".join(lines)
