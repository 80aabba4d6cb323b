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
import sys
import typing
from pathlib import Path
from typing import Any

import jax
import yaml
from hydra import compose as hydra_compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.errors import ConfigCompositionException, MissingConfigException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ValidationError

from armjax import curriculum, envs, parallel, physics, safety, schema, spaces
from armjax.curriculum import CurriculumConfig
from armjax.envs.base import Env
from armjax.envs.reach import ReachConfig
from armjax.ppo import PPOConfig, Trainer, make_train
from armjax.spaces.base import ActionSpace

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
GROUPS = ("env", "experiment", "ppo", "physics", "curriculum", "action_space")


@dataclasses.dataclass
class PhysicsConfig:
    backend: str = ReachConfig.physics  # mujoco | mjx | chain | auto (chain where it can; else mujoco on a CPU, mjx on a GPU)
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
    """`${armjax.per_backend:${physics.backend},A,B}`: A on the CPU path
    (MuJoCo C, or `chain` on a CPU), B on an accelerator (MJX, `chain` on a
    GPU, `auto` there). An unknown backend gives A; `build` then names it."""
    if backend == "auto":
        backend = physics.resolve(backend)
    on_accelerator = backend == "mjx" or (backend == "chain" and jax.default_backend() != "cpu")
    return accelerator_value if on_accelerator else cpu_value


OmegaConf.register_new_resolver("armjax.per_backend", per_backend, replace=True)


def _env_node(family: type[ReachConfig] = ReachConfig) -> ReachConfig:
    # the physics group chooses the backend of every task
    return family(physics="${physics.backend}", constraints="${physics.constraints}")  # type: ignore[arg-type]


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
    # the safety checker's rules (armjax.safety.SafetyRules fields) on every
    # command the policy gives in training and evaluation, e.g.
    # 'safety={min_clearance: 0.02}'; null: none
    safety: Any = None
    distributed: DistributedConfig = dataclasses.field(default_factory=DistributedConfig)
    # the task: its family's config (ReachConfig, or a subclass such as ArmTrackConfig)
    env: ReachConfig = dataclasses.field(default_factory=_env_node)
    physics: PhysicsConfig = dataclasses.field(default_factory=PhysicsConfig)
    action_space: ActionSpaceConfig = dataclasses.field(default_factory=ActionSpaceConfig)
    curriculum: CurriculumConfig = dataclasses.field(default_factory=CurriculumConfig)
    # one setting, two names: the command line's total_env_steps is PPO's
    ppo: PPOConfig = dataclasses.field(
        default_factory=lambda: PPOConfig(total_env_steps="${total_env_steps}"))  # type: ignore[arg-type]


def env_class(overrides: list[str]) -> type[ReachConfig]:
    """The config dataclass of the task `overrides` choose (`env=<task>`, else
    the default one): its preset's family's (`armjax.envs.FAMILIES`)."""
    chosen = {o.split("=", 1)[0].lstrip("+~"): o.split("=", 1)[1] for o in overrides if "=" in o}
    name = chosen.get("env") or _default_env()
    try:
        return envs.family(envs.preset(name)).config
    except ValueError:  # an unknown task: composing names the valid ones
        return ReachConfig


def _default_env() -> str:
    doc = yaml.safe_load((CONFIG_DIR / "config.yaml").read_text())
    return next(d["env"] for d in doc["defaults"] if isinstance(d, dict) and "env" in d)


def register(env: type[ReachConfig] = ReachConfig) -> None:
    """The schema, with `env` the task's config dataclass, and the action spaces
    (options from their signatures) in Hydra's ConfigStore."""
    store = ConfigStore.instance()
    store.store(name="train_schema", node=_writable(OmegaConf.structured(TrainConfig(env=_env_node(env)))))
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
    task = env_class(overrides)
    for item in overrides:
        key = item.split("=", 1)[0]
        if key == "ppo.total_env_steps":
            raise ValueError(f"{item}: the run's length is set as total_env_steps=...")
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
                break  # a dict-valued setting (reward_scales, robust.obs_noise, options): its keys are checked later
            fields = {f.name: f for f in dataclasses.fields(node)}
            if part not in fields:
                where = ".".join(path[:depth]) or "the top level"
                raise ValueError(f"unknown option {key}; valid at {where}: {', '.join(fields)}")
            hint = task if path[:depth + 1] == ["env"] else typing.get_type_hints(node)[part]
            node = hint if dataclasses.is_dataclass(hint) else None


def compose(overrides: list[str] | None = None) -> dict:
    """The config `python train.py <overrides>` would run, as a plain dict.

    For notebooks and scripts: `train(compose(["env=arm_reach", "seed=1"]))`.
    """
    overrides = list(overrides or [])
    if any(o.startswith("resume=") and o != "resume=null" for o in overrides):
        return resume_config(overrides)
    check_overrides(overrides)
    register(env_class(overrides))
    try:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base=None):
            cfg = hydra_compose(config_name="config", overrides=with_experiment(overrides))
    except MissingConfigException as e:
        raise ValueError(_missing_option(e)) from None
    except ConfigCompositionException as e:
        raise ValueError(_bad_value(e)) from None
    cfg = plain(cfg)
    cfg.pop("hydra", None)
    cfg["ppo"].pop("total_env_steps", None)  # the top-level key is the one name of this setting
    validate(cfg)
    return cfg


# what a continuation may change: how long it trains, how it reports, where it
# runs (and distributed.*, which describe this launch)
RESUME_KEYS = ("total_env_steps", "eval_episodes", "eval_seed", "checkpoint_every", "progress", "video",
               "compile_cache", "devices")


# a group choice on resume names the run's own preset where it is recorded
_GROUP_KEYS = {"env": "env.name", "action_space": "action_space.name", "physics": "physics.backend"}


def _parse(key: str, text: str) -> Any:
    """An override's value as the schema's type for top-level `key`."""
    value = yaml.safe_load(text)
    kind = typing.get_type_hints(TrainConfig).get(key)
    if kind in (float, int) and isinstance(value, str):
        try:
            value = float(value) if kind is float else int(value)
        except ValueError:
            raise ValueError(f"{key}={text}: must be {'a number' if kind is float else 'an integer'}") from None
    return float(value) if kind is float and isinstance(value, int) else value


def _flat(cfg: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in cfg.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def resume_config(overrides: list[str]) -> dict:
    """The saved config of `resume=<run dir>` with the continuation settings
    of `overrides` applied (`RESUME_KEYS`); any other setting that differs from
    the run's is an error naming it: the saved config defines the run."""
    run_dir = next(o.split("=", 1)[1] for o in overrides if o.startswith("resume="))
    path = Path(run_dir) / "config.yaml"
    if not path.exists():
        raise FileNotFoundError(f"resume={run_dir}: no config.yaml there (not a run directory)")
    saved = envs.nested_run(yaml.safe_load(path.read_text()))
    flat, changes, differ = _flat(saved), {}, []
    # how this process is launched, not how the run was: distributed.* come from the command line
    launch = dataclasses.asdict(DistributedConfig())
    for item in overrides:
        key, _, text = item.lstrip("+").partition("=")
        if key == "resume":
            continue
        if key.startswith("distributed.") and key.split(".", 1)[1] in launch:
            launch[key.split(".", 1)[1]] = yaml.safe_load(text)
            continue
        key = _GROUP_KEYS.get(key, key)  # env=<task>: the run's env.name
        if key in RESUME_KEYS:
            changes[key] = _parse(key, text)
        elif key not in flat or flat[key] != yaml.safe_load(text):
            differ.append(f"{key} (run: {flat.get(key, 'unset')!r}, given: {text})")
    if differ:
        raise ValueError(f"resume={run_dir}: the saved config.yaml defines the run, so these cannot change: "
                         f"{'; '.join(differ)}. A continuation may set {', '.join(RESUME_KEYS)}; "
                         "for other settings start a new run with init_from=" + run_dir)
    cfg = {**saved, **changes, "distributed": launch, "resume": run_dir}
    validate(cfg)
    changed = [f"{k} {saved.get(k)!r} -> {v!r}" for k, v in changes.items() if saved.get(k) != v]
    if changed:
        print(f"resume={run_dir}: " + ", ".join(changed), file=sys.stderr)
    return cfg


def _missing_option(e: MissingConfigException) -> str:
    """Hydra's "Could not find 'env/foo'" as one line naming the valid choices."""
    group, _, name = (e.missing_cfg_file or "").partition("/")
    options = sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))
    if group == "action_space":
        options = list(spaces.SPACES)
    return f"{group}={name}: no such preset; choose one of {', '.join(options)}"


def _bad_value(e: ConfigCompositionException) -> str:
    """An override the schema's types reject, as `key=value: must be ...`."""
    cause = e.__cause__
    if isinstance(cause, ValidationError):
        key = cause.full_key
        kind = {"Integer": "an integer", "Float": "a number", "Boolean": "true or false"}
        wanted = next((v for k, v in kind.items() if k in str(cause)), "of the schema's type")
        value = next((o.split("=", 1)[1] for o in str(e).split() if o.startswith(f"{key}=")), None)
        return f"{key}={value if value is not None else '?'}: must be {wanted}"
    return str(e).splitlines()[0]


# the allowed values of the run's own settings (armjax.schema.check)
RUN_LIMITS = {"seed": ">= 0", "total_env_steps": "> 0", "chunk_iterations": ">= 1", "checkpoint_every": ">= 1",
              "eval_episodes": ">= 0", "eval_seed": ">= 0"}


def validate(cfg: dict) -> None:
    """Every setting of a composed config checked against its type and range
    before anything is compiled or written; raises ValueError naming the
    key, the value and what is allowed."""
    scalars = {f.name: cfg[f.name] for f in dataclasses.fields(TrainConfig)
               if f.name in cfg and not isinstance(cfg[f.name], dict)}
    schema.check(TrainConfig(**scalars), RUN_LIMITS, "")
    ppo_config(cfg)
    envs.make_config(cfg["env"]["name"], **{k: v for k, v in cfg["env"].items() if k != "name"})
    curriculum.make_config(cfg.get("curriculum"))
    space = cfg.get("action_space") or {}
    valid = spaces.options(space.get("name", ActionSpaceConfig.name))
    bad = sorted(set(space.get("options") or {}) - set(valid))
    if bad:
        raise ValueError(f"action_space.options {bad} do not apply to {space.get('name')}; valid: {', '.join(valid)} "
                         f"(an option an experiment preset sets is dropped with ~action_space.options.{bad[0]})")
    safety_rules(cfg)
    devices = cfg.get("devices", "all")
    if devices != "all" and (isinstance(devices, bool) or not isinstance(devices, int) or devices < 1):
        raise ValueError(f"devices={devices!r}: choose 'all' or a count >= 1")


def plain(cfg: Any) -> dict:
    """A Hydra/OmegaConf config (or a dict) as plain, resolved Python containers."""
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    return OmegaConf.to_container(OmegaConf.create(cfg), resolve=True)


def ppo_config(cfg: dict) -> PPOConfig:
    opts = {**cfg["ppo"], "total_env_steps": cfg["total_env_steps"]}
    return schema.build(PPOConfig, opts, "ppo")


def make_env(cfg: dict, **overrides: Any) -> Env:
    """The environment `cfg` describes (a composed or saved run config), with
    `overrides`; behind the safety checker where `cfg["safety"]` sets its rules."""
    opts = dict(cfg["env"])
    physics = cfg.get("physics") or {}
    opts.update({k: physics[f] for k, f in (("physics", "backend"), ("constraints", "constraints")) if f in physics})
    env = envs.make(opts.pop("name"), **schema.merge(opts, overrides))
    rules = safety_rules(cfg)
    return env if rules is None else safety.SafeEnv(env, rules)


def safety_rules(cfg: dict) -> safety.SafetyRules | None:
    """The checker's rules a config sets (`safety: {...}`), or None."""
    options = cfg.get("safety")
    if options is None:
        return None
    if not isinstance(options, dict):
        raise ValueError(f"safety={options!r}: give the checker's rules as a mapping, e.g. "
                         "'safety={min_clearance: 0.02}', or null")
    return schema.build(safety.SafetyRules, options, "safety")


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
