"""The run's settings: one typed tree, built once, passed down.

`TrainConfig` below is the whole run: its own settings and one dataclass per
part (`env`: the task's `ReachConfig` or a subclass, `ppo`: `PPOConfig`,
`curriculum`, `action_space`, `safety`, `planning`, `distributed`), each
holding its settings' one default. `compose(overrides)` builds it from the
YAML presets and `key=value` overrides, as `python train.py <overrides>`
does; building it is the validation. The YAML files in `armjax/configs`
hold what a preset changes:

    env/<task>.yaml          the task (env.* only); `armjax.envs.make` reads it too
    experiment/<task>.yaml   the task's trainer settings (ppo.*, curriculum);
                             `env=<task>` picks it by default
    physics/                 the backend (env.physics, env.constraints)
    ppo/, curriculum/        named alternatives of one group
    action_space/<name>      from the space's signature in `armjax.spaces`

`build(cfg)` gives the environment, action space and trainer it describes;
`to_dict` and `from_dict` are its form in a run's `config.yaml`.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import sys
import typing
from pathlib import Path
from typing import Any

import jax
import yaml
from hydra import compose as hydra_compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.errors import ConfigCompositionException, MissingConfigException, OverrideParseException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ValidationError

from armjax import curriculum, envs, parallel, physics, safety, schema, spaces
from armjax.curriculum import CurriculumConfig
from armjax.envs.base import Env
from armjax.envs.reach import ReachConfig
from armjax.parallel import DistributedConfig
from armjax.planning.config import PlanningConfig
from armjax.ppo import PPOConfig, Trainer, make_train
from armjax.safety import SafetyRules
from armjax.spaces.base import ActionSpace

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
GROUPS = ("env", "experiment", "ppo", "physics", "curriculum", "action_space")


@dataclasses.dataclass(frozen=True)
class ActionSpaceConfig:
    name: str = "continuous"
    options: dict[str, Any] = dataclasses.field(default_factory=dict)  # the space's keyword options

    def __post_init__(self):
        if self.name not in spaces.SPACES:
            raise ValueError(f"action_space={self.name}: no such preset; choose one of {', '.join(spaces.SPACES)}")
        valid = spaces.options(self.name)
        bad = sorted(set(self.options) - set(valid))
        if bad:
            raise ValueError(f"action_space.options {bad} do not apply to {self.name}; valid: {', '.join(valid)} "
                             f"(an option an experiment preset sets is dropped with ~action_space.options.{bad[0]})")


def per_backend(backend: str, cpu_value: Any, accelerator_value: Any) -> Any:
    """`${armjax.per_backend:${env.physics},A,B}`: A on the CPU path (MuJoCo
    C, or `chain` on a CPU), B on an accelerator (MJX, `chain` on a GPU,
    `auto` there). An unknown backend gives A; building the env names it."""
    if backend == "auto":
        backend = physics.resolve(backend)
    on_accelerator = backend == "mjx" or (backend == "chain" and jax.default_backend() != "cpu")
    return accelerator_value if on_accelerator else cpu_value


OmegaConf.register_new_resolver("armjax.per_backend", per_backend, replace=True)

# the allowed values of the run's own settings (armjax.schema.check)
RUN_LIMITS = {"seed": ">= 0", "chunk_iterations": ">= 1", "checkpoint_every": ">= 1", "eval_episodes": ">= 0",
              "eval_seed": ">= 0"}


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    seed: int = 0
    run_name: str | None = None  # default: <env>-<date>-<time>
    runs_dir: str = "runs"
    resume: str | None = None  # runs/<name>: continue that run from its last checkpoint
    init_from: str | None = None  # runs/<name>: start from its parameters and normalizer
    chunk_iterations: int = 10  # PPO iterations per compiled host call
    checkpoint_every: int = 50  # iterations (rounded up to whole chunks)
    eval_episodes: int = 1000  # final evaluation episodes (0: none)
    eval_seed: int = 12345
    video: bool = False  # write runs/<name>/video.mp4 at the end
    # JAX's persistent compilation cache (null: off); $ARMJAX_COMPILE_CACHE
    # moves it (composing resolves the variable)
    compile_cache: str | None = '${oc.env:ARMJAX_COMPILE_CACHE,"~/.cache/armjax/jax"}'
    # the traced programs kept beside the compile cache, so that a second
    # start traces nothing (false: traced on every start, the same programs)
    keep_traces: bool = True
    progress: bool = True
    # data-parallel over devices: 'all' (every device of every process) or a
    # count; ppo.num_envs is the whole run's, split evenly over the devices
    devices: int | str = "all"
    # the safety checker's rules on every command the policy gives in training
    # and evaluation, e.g. 'safety={min_clearance: 0.02}'; null: none
    safety: SafetyRules | None = None
    distributed: DistributedConfig = dataclasses.field(default_factory=DistributedConfig)
    # the task: its family's config (ReachConfig, or a subclass such as ArmTrackConfig)
    env: ReachConfig = dataclasses.field(default_factory=ReachConfig)
    action_space: ActionSpaceConfig = dataclasses.field(default_factory=ActionSpaceConfig)
    curriculum: CurriculumConfig = dataclasses.field(default_factory=CurriculumConfig)
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
    # the planner-guided stack's IK, OMPL and timing (`python -m armjax plan ...`)
    planning: PlanningConfig = dataclasses.field(default_factory=PlanningConfig)

    def __post_init__(self):
        schema.check(self, RUN_LIMITS, "")
        if self.devices != "all" and (isinstance(self.devices, bool) or not isinstance(self.devices, int)
                                      or self.devices < 1):
            raise ValueError(f"devices={self.devices!r}: choose 'all' or a count >= 1")


def from_dict(options: dict) -> TrainConfig:
    """The TrainConfig of a composed or saved config's plain form; every
    setting is checked, a bad one named with what is allowed."""
    options = dict(options)
    env = options.pop("env", None) or {}
    rules = options.pop("safety", None)
    if rules is not None and not isinstance(rules, dict):
        raise ValueError(f"safety={rules!r}: give the checker's rules as a mapping, e.g. "
                         "'safety={min_clearance: 0.02}', or null")
    where = f"environment {env['name']!r}" if "name" in env else "env"
    built = {"env": schema.build(envs.family(env).config, env, where),
             "safety": None if rules is None else schema.build(SafetyRules, rules, "safety")}
    return schema.build(TrainConfig, {**options, **built}, "")


def to_dict(cfg: TrainConfig) -> dict:
    """`cfg` as plain containers, as a run's config.yaml holds it."""
    return schema.as_dict(cfg)


def load(path: Path) -> TrainConfig:
    """A run's saved config (runs/<name>/config.yaml), in any layout it was written in."""
    return from_dict(envs.nested_run(yaml.safe_load(Path(path).read_text())))


def env_class(overrides: list[str]) -> type[ReachConfig]:
    """The config dataclass of the task `overrides` choose (`env=<task>`, else
    the default one): its preset's family's (`armjax.envs.FAMILIES`)."""
    name = _choices(overrides).get("env") or _default_env()
    try:
        return envs.family(envs.preset(name)).config
    except ValueError:  # an unknown task: composing names the valid ones
        return ReachConfig


def _choices(overrides: list[str]) -> dict[str, str]:
    return {o.split("=", 1)[0].lstrip("+~"): o.split("=", 1)[1] for o in overrides if "=" in o}


def _default_env() -> str:
    doc = yaml.safe_load((CONFIG_DIR / "config.yaml").read_text())
    return next(d["env"] for d in doc["defaults"] if isinstance(d, dict) and "env" in d)


@functools.cache
def _schema_node(env: type[ReachConfig]) -> DictConfig:
    """TrainConfig as Hydra's schema, `env` typed as the task's config class.
    `safety` is untyped there: OmegaConf assigns no mapping to an optional
    dataclass field (`from_dict` builds the rules)."""
    hints = typing.get_type_hints(TrainConfig)
    fields = []
    for f in dataclasses.fields(TrainConfig):
        factory = env if f.name == "env" else f.default_factory
        default = (dataclasses.field(default=f.default) if factory is dataclasses.MISSING
                   else dataclasses.field(default_factory=factory))
        fields.append((f.name, {"env": env, "safety": Any}.get(f.name, hints[f.name]), default))
    return _writable(OmegaConf.structured(dataclasses.make_dataclass("TrainSchema", fields)))


def register(env: type[ReachConfig] = ReachConfig) -> None:
    """The schema, with `env` the task's config dataclass, and the action spaces
    (options from their signatures) in Hydra's ConfigStore."""
    store = ConfigStore.instance()
    store.store(name="train_schema", node=_schema_node(env))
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
    chosen = _choices(overrides)
    task = chosen.get("env")
    if "experiment" in chosen or task is None or not (CONFIG_DIR / "experiment" / f"{task}.yaml").exists():
        return list(overrides)
    return list(overrides) + [f"experiment={task}"]


def _dataclass(hint: Any) -> type | None:
    """The dataclass a field's type names (`X` or `X | None`), if any."""
    options = [hint, *typing.get_args(hint)]
    return next((h for h in options if dataclasses.is_dataclass(h)), None)


def check_overrides(overrides: list[str]) -> None:
    """One clear error for a `key=value` override whose key the schema lacks,
    naming the valid keys at that level (Hydra's own message names none)."""
    space = _choices(overrides).get("action_space", ActionSpaceConfig.name)
    task = env_class(overrides)
    for item in overrides:
        key = item.split("=", 1)[0]
        if key == "total_env_steps":
            raise ValueError(f"{item}: the run's length is set as ppo.{item}")
        if "=" not in item or key[:1] in "+~" or key.startswith("hydra.") or "." not in key:
            continue
        node: Any = TrainConfig
        path = key.split(".")
        for depth, part in enumerate(path):
            if path[:depth] == ["action_space", "options"]:
                valid = spaces.options(space)
                if part not in valid:
                    raise ValueError(f"unknown option {key}; valid for action_space={space}: "
                                     f"{', '.join(valid) or '(none)'}")
                break
            if node is None:
                break  # a dict-valued setting (reward_scales, robust.obs_noise): building checks its keys
            fields = {f.name: f for f in dataclasses.fields(node)}
            if part not in fields:
                where = ".".join(path[:depth]) or "the top level"
                raise ValueError(f"unknown option {key}; valid at {where}: {', '.join(fields)}")
            node = task if path[:depth + 1] == ["env"] else _dataclass(typing.get_type_hints(node)[part])


def start_distributed(overrides: list[str]) -> None:
    """JAX's multi-host runtime, started from `distributed.*=` overrides
    before composing: presets resolve settings by the default backend
    (`per_backend`), and JAX's runtime must start before its backends do."""
    given = {k.removeprefix("distributed."): yaml.safe_load(v) for k, _, v in (o.partition("=") for o in overrides)
             if k.startswith("distributed.")}
    if given.get("enabled") is True:
        parallel.initialize_distributed(schema.build(parallel.DistributedConfig, given, "distributed"))


def compose(overrides: list[str] | None = None) -> TrainConfig:
    """The config `python train.py <overrides>` would run, built and checked.

    For notebooks and scripts: `train(compose(["env=arm_reach", "seed=1"]))`.
    """
    # robot=<name or path> is the arm's one setting, env.robot
    overrides = [f"env.{o}" if o.startswith("robot=") else o for o in overrides or []]
    if any(o.startswith("resume=") and o != "resume=null" for o in overrides):
        return resume_config(overrides)
    check_overrides(overrides)
    start_distributed(overrides)
    register(env_class(overrides))
    try:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base=None):
            cfg = hydra_compose(config_name="config", overrides=with_experiment(overrides))
    except MissingConfigException as e:
        raise ValueError(_missing_option(e)) from None
    except ConfigCompositionException as e:
        raise ValueError(_bad_value(e)) from None
    except OverrideParseException as e:  # Hydra's grammar: a traceback and a link, as one line
        why = str(e.message or "not valid").splitlines()[0]
        raise ValueError(f"{e.override}: not a valid override ({why}); quote a value with brackets, "
                         "braces or spaces whole, e.g. 'ppo.hidden=[64,64]'") from None
    options = OmegaConf.to_container(cfg, resolve=True)
    options.pop("hydra", None)
    return from_dict(options)


# what a continuation may change: how long it trains, how it reports, where it
# runs (and distributed.*, which describe this launch)
RESUME_KEYS = ("ppo.total_env_steps", "eval_episodes", "eval_seed", "checkpoint_every", "progress", "video",
               "compile_cache", "keep_traces", "devices")


# a group choice on resume names the run's own preset where it is recorded
_GROUP_KEYS = {"env": "env.name", "action_space": "action_space.name", "physics": "env.physics"}


def _parse(key: str, text: str) -> Any:
    """An override's value as the schema's type for `key` (a RESUME_KEYS entry)."""
    value = yaml.safe_load(text)
    node: Any = TrainConfig
    *parents, leaf = key.split(".")
    for part in parents:
        node = typing.get_type_hints(node)[part]
    kind = typing.get_type_hints(node).get(leaf)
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


def _nest(flat: dict[str, Any]) -> dict:
    out: dict = {}
    for key, value in flat.items():
        *parents, leaf = key.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def resume_config(overrides: list[str]) -> TrainConfig:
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
    launch = schema.as_dict(DistributedConfig())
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
    cfg = from_dict(schema.merge(saved, {**_nest(changes), "distributed": launch, "resume": run_dir}))
    changed = [f"{k} {flat.get(k)!r} -> {v!r}" for k, v in changes.items() if flat.get(k) != v]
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
        # OmegaConf's wording: "could not be converted to Integer", "is not a valid bool"
        kind = {"Integer": "an integer", "Float": "a number", "Boolean": "true or false", "bool": "true or false"}
        wanted = next((f"must be {v}" for k, v in kind.items() if k in str(cause)), str(cause).splitlines()[0])
        value = next((o.split("=", 1)[1] for o in str(e).split() if o.startswith(f"{key}=")), None)
        return f"{key}={value if value is not None else '?'}: {wanted}"
    return str(e).splitlines()[0]


def make_env(cfg: TrainConfig, **changes: Any) -> Env:
    """The environment `cfg` describes, with `changes` to its env settings
    (dicts merge key by key); behind the safety checker where `cfg.safety` sets its rules."""
    config = schema.over(cfg.env, changes, "env") if changes else cfg.env
    env = envs.from_config(config)
    return env if cfg.safety is None else safety.SafeEnv(env, cfg.safety)


def build(cfg: TrainConfig, devices: int | str | None = None) -> tuple[Env, ActionSpace, Trainer]:
    """Environment, action space and compiled-core trainer described by `cfg`.

    `devices` (default: the config's) picks the devices the trainer runs
    data-parallel on; the state's layout is the same for every count.
    """
    env = make_env(cfg)
    space = spaces.make(cfg.action_space.name, env, **cfg.action_space.options)
    sched = curriculum.schedule(cfg.curriculum, env.default_task())
    chosen = parallel.select_devices(cfg.devices if devices is None else devices)
    if len(chosen) == 1:
        return env, space, make_train(env, space, cfg.ppo, schedule=sched)
    return env, space, parallel.make_parallel_train(env, space, cfg.ppo, chosen, schedule=sched)
