"""Data-parallel PPO over several devices and hosts: one replica per device.

`make_parallel_train` wraps `make_train(..., axis_name=AXIS)` in
`jax.shard_map` over a one-axis mesh. Each device steps its share of the
environments with its own random draws; gradients, observation statistics,
metrics and the curriculum's success rate are pooled across the mesh inside
the compiled step, so the parameters stay identical everywhere.

The state keeps the one-device layout: the per-environment arrays (the env
states and running returns) are sharded along their first axis and the rest
(parameters, optimizer, normalizers, counters) is replicated. A checkpoint
therefore has the same shapes for any device count, and the host side
(logging, checkpoints, evaluation) is the same code as on one device.

Several hosts: `initialize_distributed` starts JAX's distributed runtime
before anything touches a device; `jax.devices()` then lists every host's
devices and the same program runs on all of them (SPMD).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, PartitionSpec as P

from armjax.envs.base import Env
from armjax.ppo import PPOConfig, Trainer, TrainState, make_train
from armjax.ppo.train import TaskSchedule
from armjax.spaces.base import ActionSpace

AXIS = "devices"


@dataclasses.dataclass(frozen=True)
class DistributedConfig:
    """JAX's multi-host runtime: one `python train.py ... distributed.enabled=true`
    per host, run_name set, runs_dir on storage every host shares. Unset
    fields come from the cluster's environment (SLURM, Open MPI, ...)."""

    enabled: bool = False
    coordinator_address: str | None = None  # host:port of process 0
    num_processes: int | None = None
    process_id: int | None = None


def initialize_distributed(config: DistributedConfig) -> bool:
    """Starts JAX's distributed runtime if `config.enabled`; True when it runs.

    Unset fields are left to JAX, which reads them from the cluster's
    environment where it can (SLURM, Open MPI, Kubernetes, Cloud TPU).
    """
    if not config.enabled:
        return False
    if jax.distributed.is_initialized():  # by `config.compose`, before it resolved the presets
        return True
    kwargs = {k: getattr(config, k) for k in ("coordinator_address", "num_processes", "process_id")
              if getattr(config, k) is not None}
    jax.distributed.initialize(**kwargs)
    return True


def select_devices(devices: int | str) -> list[jax.Device]:
    """The devices a run trains on: `"all"` (every device of every host) or a count."""
    available = jax.devices()
    if devices == "all":
        return available
    if isinstance(devices, bool) or not isinstance(devices, int) or devices < 1:
        raise ValueError(f"devices={devices!r}; choose 'all' or a count from 1 to {len(available)}")
    if devices > len(available):
        raise ValueError(
            f"devices={devices}, but only {len(available)} {jax.default_backend()} device(s) are visible; "
            f"choose 'all' or a count from 1 to {len(available)}"
        )
    if jax.process_count() > 1 and devices != len(available):
        raise ValueError(
            f"devices={devices} with {jax.process_count()} processes: a multi-host run uses every "
            f"device ({len(available)}); choose 'all'"
        )
    return available[:devices]


def per_device_config(config: PPOConfig, n: int) -> PPOConfig:
    """The config of one replica: the run's environments and steps split n ways."""
    if config.num_envs % n:
        raise ValueError(f"ppo.num_envs={config.num_envs} does not split evenly over {n} devices; "
                         f"choose a multiple of {n}, or fewer devices (devices=)")
    local = dataclasses.replace(config, num_envs=config.num_envs // n)
    # the whole run's iteration count, so the schedules (learning rate) line up
    return dataclasses.replace(local, total_env_steps=config.num_iterations * local.steps_per_iteration)


def state_specs(state: TrainState) -> TrainState:
    """The PartitionSpec of every leaf: per-environment arrays split, the rest replicated."""
    split = {"env_state", "running_return"}
    return TrainState(**{
        f.name: jax.tree.map(lambda _: P(AXIS) if f.name in split else P(), getattr(state, f.name))
        for f in dataclasses.fields(state)
    })


def make_parallel_train(
    env: Env,
    space: ActionSpace,
    config: PPOConfig,
    devices: list[jax.Device],
    schedule: TaskSchedule | None = None,
) -> Trainer:
    """A `Trainer` whose `init`, `iterate` and `train` run data-parallel over `devices`.

    `config` describes the whole run (`num_envs` over all devices); its
    pieces take and return the one-device state layout (`state_specs`).
    """
    mesh = Mesh(np.asarray(devices), (AXIS,))
    local_config = per_device_config(config, len(devices))
    local = make_train(env, space, local_config, axis_name=AXIS, schedule=schedule)
    # the state's structure (the axis plays no part in it)
    plain = make_train(env, space, local_config, schedule=schedule)
    specs = state_specs(jax.eval_shape(plain.init, jax.random.PRNGKey(0)))

    def shard(f, in_specs, out_specs):
        # check_vma=False: the env code (MJX's data included) mixes per-device
        # arrays with constants in scan carries and switch branches, which the
        # varying-axes type check rejects. Replicated outputs are replicated by
        # construction: the replicas apply identical pooled updates.
        return jax.shard_map(f, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False)

    def init(key: jax.Array) -> TrainState:
        return shard(local.init, P(), specs)(key)

    def iterate(state: TrainState, n: int) -> tuple[TrainState, dict]:
        # metrics are pooled inside (make_train): the same on every replica
        return shard(lambda s: local.iterate(s, n), (specs,), (specs, P()))(state)

    def train(key: jax.Array) -> tuple[TrainState, dict]:
        return iterate(init(key), config.num_iterations)

    return local._replace(config=config, init=init, iterate=iterate, train=train)


def place_like(tree: Any, like: Any) -> Any:
    """Host arrays (a restored checkpoint) laid out over devices as `like` is."""
    return jax.tree.map(lambda x, ref: jax.device_put(x, ref.sharding), tree, like)


def state_devices(state: TrainState) -> set[jax.Device]:
    """The devices a state lives on."""
    return state.env_state.obs.sharding.device_set
