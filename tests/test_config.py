"""One source of truth: every task is the same config through the Python
registry, the command line and Gymnasium; presets hold only schema keys;
bad keys fail at once, naming the valid ones."""

from __future__ import annotations

import collections
import dataclasses
import re
import typing
from pathlib import Path

import jax
import numpy as np
import pytest
import yaml

from armjax import envs, safety
from armjax.adapters import GYMNASIUM_IDS, gymnasium_id
from armjax.config import CONFIG_DIR, TrainConfig, build, compose, from_dict, make_env, to_dict
from armjax.curriculum import CurriculumConfig
from armjax.envs.reach import ReachConfig
from armjax.ppo import PPOConfig

GROUP_SCHEMA = {"env": ReachConfig, "ppo": PPOConfig, "curriculum": CurriculumConfig, "physics": ReachConfig,
                "experiment": TrainConfig}


def _placeholder_bank(path: Path) -> None:
    """A bank of the right shapes for building arm_track (its scenes are not played)."""
    from armjax.envs.track import bank as track

    n, t, slots = 2, 3, 3
    z = np.zeros
    track.save_bank(path, {"start": z((n, 6)), "goal_qpos": z((n, 6)), "target": z((n, 3)), "path": z((n, t, 6)),
                           "length": np.ones(n, np.int32),
                           "obstacles": {"center": z((n, slots, 3)), "half_axis": z((n, slots, 3)),
                                         "radius": z((n, slots)), "active": z((n, slots), bool),
                                         "capsule": z((n, slots), bool)}})


@pytest.mark.parametrize("task", envs.names())
def test_python_cli_and_gymnasium_build_the_same_task(task, tmp_path, monkeypatch):
    gymnasium = pytest.importorskip("gymnasium")
    import armjax.adapters.gymnasium  # noqa: F401 (registers the ids)

    config = envs.make_config(task)
    track_bank = config.track.bank if config.family == "track" else None
    if track_bank:  # the preset's relative path, from a scratch working directory
        monkeypatch.chdir(tmp_path)
        _placeholder_bank(tmp_path / track_bank)

    python = envs.make(task, physics="mujoco").config
    cli = build(compose([f"env={task}", "physics=mujoco"]), devices=1)[0].config
    gym = gymnasium.make(gymnasium_id(task)).unwrapped.env.config
    assert python == cli == gym
    assert python.name == task


def test_every_task_has_a_gymnasium_id_and_an_experiment():
    assert sorted(GYMNASIUM_IDS.values()) == sorted(envs.names())
    for task in envs.names():
        assert (CONFIG_DIR / "experiment" / f"{task}.yaml").exists()


def test_the_obstacle_task_is_the_trained_one():
    """The definition the published obstacle figures come from."""
    c = envs.make_config("arm_reach_obstacles")
    o = c.obstacles
    assert (o.min_count, o.max_count, o.link_clearance_obs, c.proximity_fade) == (1, 3, True, 0.1)
    assert c.reward_scales["collision"] == -50.0 and c.reward_scales["collision_horizon"] == 1.0
    assert c.reward_scales["proximity"] == -0.5 and c.reward_scales["success"] == 10.0


def test_env_picks_its_experiment_and_the_command_line_wins():
    cfg = compose(["env=arm_reach_obstacles", "physics=mujoco"])
    assert cfg.ppo.hidden == (128, 128) and cfg.ppo.anneal_lr is True
    assert cfg.ppo.total_env_steps == 30e6 and cfg.curriculum.num_stages == 3
    cfg = compose(["env=arm_reach_obstacles", "physics=mujoco", "curriculum=none", "ppo.total_env_steps=1e5",
                   "ppo=seed_recipe"])
    assert cfg.curriculum.stages == () and cfg.ppo.total_env_steps == 1e5
    assert cfg.ppo.hidden == (256, 128)


def test_defaults_live_in_the_dataclasses():
    cfg = compose([])
    trainer = yaml.safe_load((CONFIG_DIR / "experiment" / "arm_reach.yaml").read_text())["ppo"]
    assert cfg.ppo == PPOConfig(**trainer)  # the dataclass's defaults but those its experiment names
    env = {k: v for k, v in to_dict(cfg)["env"].items() if k != "physics"}
    preset = yaml.safe_load((CONFIG_DIR / "env" / "arm_reach.yaml").read_text())

    def over(config, changes):  # a group's changes replace its fields one by one
        return dataclasses.replace(config, **{k: over(getattr(config, k), v)
                                              if dataclasses.is_dataclass(getattr(config, k)) else v
                                              for k, v in changes.items()})

    # every setting is the dataclass's default but those the preset names
    assert envs.make_config(env.pop("name"), **env) == over(ReachConfig(), preset)


def _check_keys(doc: dict, schema: type, where: str) -> list[str]:
    bad = []
    fields = {f.name: f for f in dataclasses.fields(schema)}
    hints = typing.get_type_hints(schema)
    for key, value in doc.items():
        if key == "defaults":
            continue
        if key not in fields:
            bad.append(f"{where}: {key}")
        elif isinstance(value, dict) and dataclasses.is_dataclass(hints[key]):
            bad += _check_keys(value, hints[key], f"{where}.{key}")
    return bad


@pytest.mark.parametrize("path", sorted(CONFIG_DIR.glob("*/*.yaml")), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_yaml_key_exists_in_its_dataclass(path: Path):
    doc = yaml.safe_load(path.read_text()) or {}
    # an env preset's schema is its family's config (arm_track's: ArmTrackConfig)
    schema = envs.family(envs.preset(path.stem)).config if path.parent.name == "env" else GROUP_SCHEMA[path.parent.name]
    assert _check_keys(doc, schema, str(path.relative_to(CONFIG_DIR))) == []


@pytest.mark.parametrize("override, named", [
    ("ppo.learnin_rate=1", "learning_rate"),
    ("env.succes_radius=0.1", "success"),
    ("env.success.radiu=0.1", "radius"),
    ("env.track.bank=x", "obstacles"),  # arm_reach is of the reach family: no track group
    ("totl_env_steps.x=1", "chunk_iterations"),
    ("action_space.options.bins=3", "init_log_std"),
])
def test_unknown_keys_fail_naming_the_valid_ones(override, named):
    with pytest.raises(ValueError, match=f"unknown option .*{named}"):
        compose([override])


def test_unknown_python_options_fail_naming_the_valid_ones():
    with pytest.raises(ValueError, match="valid: name, family, scene"):
        envs.make_config("arm_reach", succes_radius=0.1)
    with pytest.raises(ValueError, match="registered: arm_reach"):
        envs.make("arm_reachh")


def test_train_cli_rejects_an_unknown_key(capsys):
    from armjax.cli import train

    assert train.main(["ppo.hiden=[32]"]) == 2
    err = capsys.readouterr().err
    assert "ppo.hiden" in err and "hidden" in err


def test_the_pure_config_modules_name_what_the_code_accepts():
    from armjax.ppo import config, networks

    assert config.ACTIVATION_NAMES == tuple(networks.ACTIVATIONS)


def test_per_backend_settings_follow_the_device_the_physics_runs_on():
    from armjax.config import per_backend

    assert per_backend("mujoco", "cpu", "gpu") == "cpu" and per_backend("mjx", "cpu", "gpu") == "gpu"
    # chain runs wherever JAX runs: here, the CPU
    assert per_backend("chain", "cpu", "gpu") == ("cpu" if jax.default_backend() == "cpu" else "gpu")


def test_safety_puts_the_checker_on_every_command_and_names_a_bad_rule():
    cfg = compose(["env=arm_reach_obstacles", "safety={min_clearance: 0.02, on_jump: hold}"])
    env = make_env(cfg)
    assert isinstance(env, safety.SafeEnv) and env.rules.min_clearance == 0.02 and env.rules.on_jump == "hold"
    assert not isinstance(make_env(compose(["env=arm_reach_obstacles"])), safety.SafeEnv)
    for bad, message in (("safety={min_clearence: 0.02}", r"unknown safety option\(s\) \['min_clearence'\]; valid: "),
                         ("safety={on_jump: explode}", "on_jump='explode': choose one of clamp, scale, hold"),
                         ("safety=3", "safety=3: give the checker's rules as a mapping")):
        with pytest.raises(ValueError, match=message):
            compose(["env=arm_reach_obstacles", bad])


CONFIG_CLASSES = ("TrainConfig", "ActionSpaceConfig", "DistributedConfig", "PPOConfig", "CurriculumConfig",
                  "SafetyRules", "ReachConfig", "ObstacleConfig", "SelfCollisionConfig", "SuccessConfig",
                  "RobustConfig", "PlanningConfig", "IKConfig", "OMPLConfig", "SplineConfig", "TimingConfig")


def _count_constructions(monkeypatch) -> collections.Counter:
    """Counts each config class's own instances from here on."""
    import armjax.config as cfgmod
    from armjax import parallel
    from armjax.envs.reach import config as reach
    from armjax.planning import config as planning

    counts: collections.Counter = collections.Counter()
    modules = (cfgmod, parallel, reach, planning, safety, __import__("armjax.ppo", fromlist=["PPOConfig"]),
               __import__("armjax.curriculum", fromlist=["CurriculumConfig"]))
    classes = {getattr(m, n) for m in modules for n in CONFIG_CLASSES if hasattr(m, n)}
    for cls in classes:
        def init(self, *args, _init=cls.__init__, _cls=cls, **kwargs):
            counts[_cls.__name__] += type(self) is _cls
            _init(self, *args, **kwargs)
        monkeypatch.setattr(cls, "__init__", init)
    return counts


def test_every_config_object_is_built_once_per_start(monkeypatch, tmp_path):
    from armjax import runner

    overrides = ["env=arm_reach_obstacles", "safety={min_clearance: 0.02}", f"runs_dir={tmp_path}"]
    compose(overrides)  # Hydra's schema holds the defaults once per process: registered here
    counts = _count_constructions(monkeypatch)
    s = runner.prepare(compose(overrides))
    build(s.cfg)
    # the run's name is filled in once (dataclasses.replace), nothing else is built again
    assert counts == {name: 1 for name in CONFIG_CLASSES} | {"TrainConfig": 2}


def test_a_built_config_round_trips_through_its_file_form():
    cfg = compose(["env=arm_track", "safety={on_jump: hold}", "ppo.hidden=[32]", "seed=4"])
    assert from_dict(to_dict(cfg)) == cfg and type(cfg.env).__name__ == "ArmTrackConfig"
    assert cfg.ppo.hidden == (32,) and cfg.safety.on_jump == "hold" and cfg.seed == 4


def test_the_run_length_has_one_name():
    with pytest.raises(ValueError, match=r"total_env_steps=1e5: the run's length is set as ppo.total_env_steps=1e5"):
        compose(["total_env_steps=1e5"])
    assert compose(["ppo.total_env_steps=1e5"]).ppo.total_env_steps == 1e5


def test_no_module_reads_settings_by_key():
    """Settings are attributes of the built config; only the modules that
    read the plain form (Hydra's output, a run's config.yaml) use keys."""
    root = Path(__file__).resolve().parents[1]
    pattern = re.compile(r"\b(cfg|config|saved)(\[|\.get\()[\"']")
    hits = [f"{p.relative_to(root)}:{i}" for p in (root / "armjax").rglob("*.py")
            if p.relative_to(root).as_posix() not in ("armjax/config.py", "armjax/envs/migrate.py")
            for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert hits == []
