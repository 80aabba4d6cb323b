"""The run's settings: one schema, presets that hold only their changes.

The schema is `TrainConfig` below, made of the dataclasses that own each
setting's default (`ReachConfig`, `PPOConfig`, `CurriculumConfig`, ...).
It is registered with Hydra's ConfigStore, so `python train.py` type-checks
every key against it. The YAML files in `armjax/configs` hold what a preset
changes:

    env/<task>.yaml          the task (env.* only); `armjax.envs.make` reads it too
    experiment/<task>.yaml   the task's trainer settings (ppo.*, curriculum,
                             total_env_steps); `env=<task>` picks it by default
    ppo/, physics/, curriculum/   named alternatives of one group
    action_space/<name>      from the space's signature in `armjax.spaces`

`compose(overrides)` gives the config `python train.py <overrides>` runs,
and `build(cfg)` the environment, action space and trainer it describes.
"""

from __future__ import annotations

import dataclasses
import inspect
import typing
from pathlib import Path
from typing import Any

from hydra import compose as hydra_compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from armjax import curriculum, envs, parallel, physics, schema, spaces
from armjax.curriculum import CurriculumConfig
from armjax.envs.base import Env
from armjax.envs.reach import ReachConfig
from armjax.ppo import PPOConfig, Trainer, make_train
from armjax.spaces.base import ActionSpace

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
GROUPS = ("env", "experiment", "ppo", "physics", "curriculum", "action_space")


@dataclasses.dataclass
class PhysicsConfig:
    backend: str = ReachConfig.physics  # mujoco | mjx | auto (mujoco on a CPU, mjx on a GPU)
    constraints: bool = ReachConfig.constraints


@dataclasses.dataclass
class ActionSpaceConfig:
    name: str = "continuous"
    options: dict[str, Any] = dataclasses.field(default_factory=dict)  # the space's keyword options


@dataclasses.dataclass
class DistributedConfig:
    """JAX's multi-host runtime: one `python train.py ... distributed.enabled=true`
    per host, run_name set, runs_dir on storage every host shares. Unset
    fields come from the cluster's environment (SLURM, Open MPI, ...)."""

    enabled: bool = False
    coordinator_address: str | None = None  # host:port of process 0
    num_processes: int | None = None
    process_id: int | None = None


def per_backend(backend: str, cpu_value: Any, accelerator_value: Any) -> Any:
    """`${armjax.per_backend:${physics.backend},A,B}`: A where the physics is
    MuJoCo C (the CPU path), B where it is MJX (`auto` on an accelerator).
    An unknown backend gives A; `build` then names it."""
    if backend == "auto":
        backend = physics.resolve(backend)
    return accelerator_value if backend == "mjx" else cpu_value


OmegaConf.register_new_resolver("armjax.per_backend", per_backend, replace=True)


def _env_node() -> ReachConfig:
    # the physics group chooses the backend of every task
    return ReachConfig(physics="${physics.backend}", constraints="${physics.constraints}")  # type: ignore[arg-type]


@dataclasses.dataclass
class TrainConfig:
    seed: int = 0
    total_env_steps: float = PPOConfig.total_env_steps
    run_name: str | None = None  # default: <env>-<date>-<time>
    runs_dir: str = "runs"
    resume: str | None = None  # runs/<name>: continue that run from its last checkpoint
    init_from: str | None = None  # runs/<name>: start from its parameters and normalizer
    chunk_iterations: int = 10  # PPO iterations per compiled host call
    checkpoint_every: int = 50  # iterations (rounded up to whole chunks)
    eval_episodes: int = 1000  # final evaluation episodes (0: none)
    eval_seed: int = 12345
    video: bool = False  # write runs/<name>/video.mp4 at the end
    # JAX's persistent compilation cache (null: off); $ARMJAX_COMPILE_CACHE moves it
    compile_cache: str | None = '${oc.env:ARMJAX_COMPILE_CACHE,"~/.cache/armjax/jax"}'
    progress: bool = True
    # data-parallel over devices: 'all' (every device of every process) or a
    # count; ppo.num_envs is the whole run's, split evenly over the devices
    devices: Any = "all"
    distributed: DistributedConfig = dataclasses.field(default_factory=DistributedConfig)
    env: ReachConfig = dataclasses.field(default_factory=_env_node)
    physics: PhysicsConfig = dataclasses.field(default_factory=PhysicsConfig)
    action_space: ActionSpaceConfig = dataclasses.field(default_factory=ActionSpaceConfig)
    curriculum: CurriculumConfig = dataclasses.field(default_factory=CurriculumConfig)
    # one setting, two names: the command line's total_env_steps is PPO's
    ppo: PPOConfig = dataclasses.field(
        default_factory=lambda: PPOConfig(total_env_steps="${total_env_steps}"))  # type: ignore[arg-type]


def register() -> None:
    """The schema and the action spaces (options from their signatures) in Hydra's ConfigStore."""
    store = ConfigStore.instance()
    store.store(name="train_schema", node=_writable(OmegaConf.structured(TrainConfig)))
    for name, factory in spaces.SPACES.items():
        params = list(inspect.signature(factory).parameters.values())[1:]
        options = {p.name: list(p.default) if isinstance(p.default, tuple) else p.default for p in params}
        store.store(group="action_space", name=name, node={"name": name, "options": options})


def _writable(node: DictConfig) -> DictConfig:
    """`node` with the read-only flag OmegaConf gives frozen dataclasses lifted,
    so that presets and overrides can change their fields."""
    OmegaConf.set_readonly(node, False)
    for value in node.values():
        if isinstance(value, DictConfig):
            _writable(value)
    return node


def with_experiment(overrides: list[str]) -> list[str]:
    """`overrides` with `experiment=<task>` added for `env=<task>`, unless one is given."""
    chosen = {o.split("=", 1)[0].lstrip("+~"): o.split("=", 1)[1] for o in overrides if "=" in o}
    task = chosen.get("env")
    if "experiment" in chosen or task is None or not (CONFIG_DIR / "experiment" / f"{task}.yaml").exists():
        return list(overrides)
    return list(overrides) + [f"experiment={task}"]


def check_overrides(overrides: list[str]) -> None:
    """One clear error for a `key=value` override whose key the schema lacks,
    naming the valid keys at that level (Hydra's own message names none)."""
    groups = {o.split("=", 1)[0]: o.split("=", 1)[1] for o in overrides if "=" in o and "." not in o.split("=")[0]}
    for item in overrides:
        key = item.split("=", 1)[0]
        if "=" not in item or key[:1] in "+~" or key.startswith("hydra.") or "." not in key:
            continue
        node: Any = TrainConfig
        path = key.split(".")
        for depth, part in enumerate(path):
            if path[:depth] == ["action_space", "options"]:
                valid = spaces.options(groups.get("action_space", ActionSpaceConfig.name))
                if part not in valid:
                    raise ValueError(f"unknown option {key}; valid for action_space="
                                     f"{groups.get('action_space', ActionSpaceConfig.name)}: {', '.join(valid) or '(none)'}")
                break
            if not dataclasses.is_dataclass(node):
                break  # a dict-valued setting (reward_scales, obs_noise, options): its keys are checked later
            fields = {f.name: f for f in dataclasses.fields(node)}
            if part not in fields:
                where = ".".join(path[:depth]) or "the top level"
                raise ValueError(f"unknown option {key}; valid at {where}: {', '.join(fields)}")
            hint = typing.get_type_hints(node)[part]
            node = hint if dataclasses.is_dataclass(hint) else None


def compose(overrides: list[str] | None = None) -> dict:
    """The config `python train.py <overrides>` would run, as a plain dict.

    For notebooks and scripts: `train(compose(["env=arm_reach", "seed=1"]))`.
    """
    check_overrides(list(overrides or []))
    register()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base=None):
        cfg = hydra_compose(config_name="config", overrides=with_experiment(list(overrides or [])))
    cfg = plain(cfg)
    cfg.pop("hydra", None)
    return cfg


def plain(cfg: Any) -> dict:
    """A Hydra/OmegaConf config (or a dict) as plain, resolved Python containers."""
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    return OmegaConf.to_container(OmegaConf.create(cfg), resolve=True)


def ppo_config(cfg: dict) -> PPOConfig:
    opts = {**cfg["ppo"], "total_env_steps": float(cfg["total_env_steps"])}
    return schema.build(PPOConfig, opts, "ppo")


def make_env(cfg: dict, **overrides: Any) -> Env:
    """The environment `cfg` describes (a composed or saved run config), with `overrides`."""
    opts = dict(cfg["env"])
    physics = cfg.get("physics") or {}
    opts.update({k: physics[f] for k, f in (("physics", "backend"), ("constraints", "constraints")) if f in physics})
    return envs.make(opts.pop("name"), **schema.merge(opts, overrides))


def build(cfg: Any, devices: int | str | None = None) -> tuple[Env, ActionSpace, Trainer]:
    """Environment, action space and compiled-core trainer described by `cfg`.

    `devices` (default: the config's) picks the devices the trainer runs
    data-parallel on; the state's layout is the same for every count.
    """
    cfg = plain(cfg)
    env = make_env(cfg)
    space_cfg = cfg.get("action_space") or {"name": "continuous"}
    space = spaces.make(space_cfg["name"], env, **(space_cfg.get("options") or {}))
    sched = curriculum.schedule(curriculum.make_config(cfg.get("curriculum")), env.default_task())
    chosen = parallel.select_devices(cfg.get("devices", 1) if devices is None else devices)
    if len(chosen) == 1:
        return env, space, make_train(env, space, ppo_config(cfg), schedule=sched)
    return env, space, parallel.make_parallel_train(env, space, ppo_config(cfg), chosen, schedule=sched)
