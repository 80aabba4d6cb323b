"""Sweeps (`python train.py -m ...`) and Hydra's command-line conventions:
the grid through Hydra's sweeper, one run directory per job, the summary
table, continuing a sweep, launchers, and the one-line errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml

from armjax import sweep
from armjax.cli import train as train_cli

SMALL = ["ppo.num_envs=64", "ppo.rollout_length=8", "ppo.num_minibatches=2", "ppo.num_epochs=1",
         "ppo.hidden=[32,32]", "chunk_iterations=2", "checkpoint_every=2", "progress=false", "physics=chain",
         "ppo.total_env_steps=1024"]
# the programs of tests/test_train.py's runs (16 evaluation episodes): the suite's compile cache serves them
EVAL = "eval_episodes=16"


def _read_csv(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_a_sweep_runs_its_grid_writes_a_summary_and_continues(tmp_path, capsys):
    """`-m seed=0,1`: two run directories named by job number and swept
    value, a summary of their held-out evaluation; the same command again
    (with the sweep's name) keeps the finished runs and trains nothing."""
    args = ["-m", *SMALL, EVAL, "seed=0,1", f"runs_dir={tmp_path}", "run_name=grid"]
    assert train_cli.main(args) == 0
    out = capsys.readouterr()
    grid = tmp_path / "grid"
    assert sorted(p.name for p in grid.iterdir()) == ["0-seed=0", "1-seed=1", "multirun.yaml", "summary.csv",
                                                       "summary.md"]
    rows = _read_csv(grid / "summary.csv")
    assert [(r["job"], r["swept"], r["status"]) for r in rows] == [("0", "seed=0", "done"), ("1", "seed=1", "done")]
    for r in rows:
        ev = json.loads((Path(r["run_dir"]) / "eval.json").read_text())
        assert float(r["success"]) == ev["deterministic"]["success_rate"]
        assert yaml.safe_load((Path(r["run_dir"]) / "config.yaml").read_text())["seed"] == int(r["job"])
    assert "| 0 | seed=0 | done |" in out.out and "| job | swept | status | success |" in out.out
    assert "Traceback" not in out.err
    before = {p: p.stat().st_mtime_ns for p in grid.rglob("metrics.jsonl")}
    assert train_cli.main(args) == 0  # continued: both finished, nothing retrained
    assert {p: p.stat().st_mtime_ns for p in grid.rglob("metrics.jsonl")} == before
    assert [r["status"] for r in _read_csv(grid / "summary.csv")] == ["done", "done"]


def test_job_names_cannot_collide_and_sweep_names_are_claimed(tmp_path):
    assert sweep.job_name(3, "ppo.learning_rate=0.0003,seed=1") == "3-ppo.learning_rate=0.0003,seed=1"
    assert sweep.job_name(0, "env.robot=/arms/x.urdf") == "0-env.robot=_arms_x.urdf"
    assert sweep.job_name(0, "") == "0"
    from armjax import rundir

    first, made = rundir.claim(tmp_path, "arm_reach-sweep-20261225-010203", fixed=False)
    second, made_too = rundir.claim(tmp_path, "arm_reach-sweep-20261225-010203", fixed=False)
    assert made and made_too and second.name == first.name + "-2"


def test_every_job_is_checked_before_any_runs(tmp_path, capsys):
    assert train_cli.main(["-m", *SMALL, "seed=0,1", "ppo.num_envs=64,0", f"runs_dir={tmp_path}"]) == 2
    assert capsys.readouterr().err.strip() == "error: ppo.num_envs=0: must be >= 1"
    assert list(tmp_path.iterdir()) == []
    assert train_cli.main(["-m", "seed=0,1", "run_name=a,b", f"runs_dir={tmp_path}"]) == 2
    assert "run_name= name the sweep" in capsys.readouterr().err
    assert train_cli.main(["-m", "seed=range(0,3)", "ppo.learning_rate=interval(1e-4,1e-2)"]) == 2
    assert "hydra/sweeper=optuna" in capsys.readouterr().err


@pytest.mark.parametrize("multirun", [[], ["-m"]])
def test_a_malformed_override_is_one_line(tmp_path, capsys, multirun):
    assert train_cli.main([*multirun, "ppo.hidden=[64", f"runs_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == ("error: ppo.hidden=[64: not a valid override (no viable alternative at input '[64'); "
                           "quote a value with brackets, braces or spaces whole, e.g. 'ppo.hidden=[64,64]'")
    assert list(tmp_path.iterdir()) == []


def test_cfg_job_help_and_unknown_flags(capsys):
    assert train_cli.main(["env=arm_reach", "seed=3", "--cfg", "job"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["seed"] == 3
    assert train_cli.main(["seed=3", "--cfg"]) == 0  # the short form, as before
    assert yaml.safe_load(capsys.readouterr().out)["seed"] == 3
    assert train_cli.main(["-m", "seed=1,2", "--cfg", "job"]) == 0
    printed = capsys.readouterr().out
    assert "# job 0: seed=1" in printed and "# job 1: seed=2" in printed
    assert train_cli.main(["--help"]) == 0 and "Exit codes" in capsys.readouterr().out
    assert train_cli.main(["--frobnicate"]) == 2
    assert "--frobnicate: unknown flag" in capsys.readouterr().err


def _quiet_submitit(monkeypatch) -> None:
    """submitit configures logging when imported, which closes every
    handler there is, pytest's capture among them: not in tests."""
    monkeypatch.setenv("SUBMITIT_LOG_LEVEL", "NOCONFIG")


def test_the_slurm_launcher_builds_its_job_array(tmp_path, monkeypatch, capsys):
    """`hydra/launcher=submitit_slurm` through Hydra's launcher API, up to
    the sbatch script submitit would submit (no cluster here: the
    submission is caught)."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    _quiet_submitit(monkeypatch)
    from submitit.slurm.slurm import SlurmExecutor

    scripts = []

    class Submitted(Exception):
        pass

    def submit(self, command):
        scripts.append(self._make_submission_file_text(command, "uid"))
        raise Submitted

    monkeypatch.setattr(SlurmExecutor, "_submit_command", submit)
    monkeypatch.setattr(SlurmExecutor, "affinity", classmethod(lambda cls: 2))  # "srun is here"
    args = ["-m", *SMALL, "seed=0,1,2", f"runs_dir={tmp_path}", "run_name=slurm", "hydra/launcher=submitit_slurm",
            "hydra.launcher.partition=gpu", "hydra.launcher.gpus_per_node=1", "hydra.launcher.timeout_min=240",
            "hydra.launcher.signal_delay_s=300", "hydra.launcher.max_num_timeout=3"]
    with pytest.raises(Submitted):
        train_cli.main(args)
    (script,) = scripts
    for line in ("#SBATCH --partition=gpu", "#SBATCH --array=0-2%3", "#SBATCH --time=240", "#SBATCH --gpus-per-node=1",
                 "#SBATCH --signal=USR2@300", "-m submitit.core._submit"):
        assert line in script, script
    assert str(tmp_path / "slurm" / ".submitit") in script
    assert train_cli.main([*args, "--cfg", "hydra"]) == 0
    launcher = yaml.safe_load(capsys.readouterr().out)["hydra"]["launcher"]
    assert launcher["partition"] == "gpu" and launcher["_target_"].endswith("SlurmLauncher")


@pytest.mark.slow
def test_the_submitit_local_executor_runs_a_job(tmp_path, capsys, monkeypatch):
    """The submitit launcher end to end, its job in a process of its own."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    _quiet_submitit(monkeypatch)
    args = ["-m", *SMALL, "eval_episodes=0", "seed=0", f"runs_dir={tmp_path}", "run_name=local",
            "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10"]
    assert train_cli.main(args) == 0, capsys.readouterr().err[-3000:]
    (row,) = _read_csv(tmp_path / "local" / "summary.csv")
    assert row["status"] == "done" and row["env_steps"] == "1024"
    assert (tmp_path / "local" / ".submitit").is_dir()
