"""Data-parallel training: several devices of one process, several processes of one run."""

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from armjax import checkpoint, parallel
from armjax.ppo import PPOConfig

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "env=arm_reach",
    "ppo.num_envs=64",
    "ppo.rollout_length=8",
    "ppo.num_minibatches=2",
    "ppo.num_epochs=2",
    "ppo.hidden=[32,32]",
    "ppo.max_reset_fraction=1.0",  # one reset path: a quicker compile
    f"ppo.total_env_steps={64 * 8 * 8}",  # 8 iterations
    "chunk_iterations=2",
    "checkpoint_every=4",
    "eval_episodes=0",  # the final evaluation runs on one device whatever the run's count
    "compile_cache=null",
    "progress=false",
]


def _train(runs: Path, *args: str, devices: int | None = None, **popen) -> subprocess.Popen:
    """`python train.py` in a fresh process; `devices` forces that many CPU devices."""
    env = dict(os.environ)
    flags = env.get("XLA_FLAGS", "")
    if devices is not None:
        flags += f" --xla_force_host_platform_device_count={devices}"
    env["XLA_FLAGS"] = flags
    cmd = [sys.executable, str(ROOT / "train.py"), f"runs_dir={runs}", *TINY, *args]
    return subprocess.Popen(cmd, cwd=runs, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            **popen)


def _finish(proc: subprocess.Popen) -> str:
    out, _ = proc.communicate(timeout=400)
    assert proc.returncode == 0, out[-3000:]
    return out


def _assert_same(a: dict, b: dict) -> None:
    flat_a = jax.tree_util.tree_flatten_with_path(a)[0]
    flat_b = dict(jax.tree_util.tree_flatten_with_path(b)[0])
    assert len(flat_a) == len(flat_b)
    for path, x in flat_a:
        assert np.array_equal(np.asarray(x), np.asarray(flat_b[path])), jax.tree_util.keystr(path)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_train_as_one_and_resume_bit_for_bit_on_two_devices_of_one(tmp_path):
    """A run of two processes (one device each, JAX's distributed runtime),
    killed after its iteration-4 checkpoint and resumed by one process with two
    devices: the resumed iterations give the two-process run's state bit for
    bit, so both layouts compute the same thing and checkpoints move between them."""
    port = _free_port()
    procs = [
        _train(tmp_path, "run_name=two", "distributed.enabled=true", f"distributed.coordinator_address=localhost:{port}",
               "distributed.num_processes=2", f"distributed.process_id={i}")
        for i in (0, 1)
    ]
    for p in procs:
        _finish(p)
    run = tmp_path / "two"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["devices"] == 2 and summary["num_envs"] == 64 and summary["env_steps"] == 64 * 8 * 8
    # the primary process alone wrote the metrics: one row per iteration
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 8
    shutil.copytree(run / "checkpoints", tmp_path / "uninterrupted")
    whole = checkpoint.manager(tmp_path / "uninterrupted")
    reference = whole.restore(8, args=checkpoint.ocp.args.StandardRestore())
    # each device stepped its own environments (its own keys)
    obs = np.asarray(reference["env_state"]["obs"])
    assert obs.shape[0] == 64 and not np.allclose(obs[:32], obs[32:])

    shutil.rmtree(run / "checkpoints" / "8")
    out = _finish(_train(tmp_path, f"resume={run}", devices=2))
    assert "resumed at 4" in out
    resumed = checkpoint.manager(run / "checkpoints").restore(8, args=checkpoint.ocp.args.StandardRestore())
    _assert_same(resumed, reference)


def test_a_distributed_start_composes_a_preset_that_reads_the_backend():
    """`per_backend` (arm_reach_obstacles' sizes) asks JAX for its default
    backend, which starts the backends; JAX's multi-host runtime must start
    before them, so `compose` starts it first."""
    code = ("import jax; from armjax import config; "
            f"cfg = config.compose(['env=arm_reach_obstacles', 'distributed.enabled=true', "
            f"'distributed.coordinator_address=localhost:{_free_port()}', 'distributed.num_processes=1', "
            "'distributed.process_id=0']); "
            "print(jax.distributed.is_initialized(), cfg.ppo.num_envs)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["True", "1024"]


def test_device_choice_errors_name_the_value_and_the_choices():
    n = len(jax.devices())
    assert parallel.select_devices("all") == jax.devices()
    assert parallel.select_devices(1) == jax.devices()[:1]
    for bad in (0, -1, "two", True, n + 1):
        with pytest.raises(ValueError, match="choose 'all' or a count from 1 to"):
            parallel.select_devices(bad)
    with pytest.raises(ValueError, match="ppo.num_envs=100 does not split evenly over 3 devices"):
        parallel.per_device_config(PPOConfig(num_envs=100, num_minibatches=4), 3)


def test_per_device_config_keeps_the_runs_iteration_count():
    run = PPOConfig(num_envs=2048, rollout_length=16, total_env_steps=97 * 2048 * 16 - 5)
    local = parallel.per_device_config(run, 8)
    assert local.num_envs == 256
    assert local.num_iterations == run.num_iterations == 97
