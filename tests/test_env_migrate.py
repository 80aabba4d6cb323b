"""Run configs with the env settings held flat (`env.min_obstacles`,
`env.track_bank`, ...) read back in the grouped layout: `armjax.envs.nested`."""

import dataclasses

import pytest
import yaml

from armjax import envs
from armjax.artifacts import read_config
from armjax.config import from_dict, resume_config, to_dict
from armjax.envs.migrate import FLAT_KEYS, is_flat, nested

# the env section of an arm_reach_obstacles run's config.yaml in the flat layout
FLAT_OBSTACLES = {
    "name": "arm_reach_obstacles", "scene": "scene_reach", "physics": "auto", "constraints": False, "ctrl_dt": 0.02,
    "episode_length": 100, "success_radius": 0.02, "target_region": "home", "target_range": 1.0,
    "min_target_height": 0.1, "start_region": "home", "workspace_scale": 1.0, "init_noise": 0.1,
    "velocity_limits": [3.14, 3.14, 3.14, 2.6, 2.6, 2.6], "velocity_obs_scale": 5.0, "target_fine_scale": 0.0,
    "joint_limit_fraction": 0.95, "table_height": 0.0, "table_collision": True, "self_collision": True,
    "acm": "aubo_i5", "self_margin": 0.005, "self_clearance_obs": False, "self_proximity_margin": 0.01,
    "self_guard": 0.005, "success_mode": "touch", "settle_speed": 0.05, "settle_steps": 10,
    "reward_scales": {"distance": -2.0, "success": 10.0, "collision": -50.0, "action_rate": -0.1,
                      "joint_limit": -0.5, "collision_horizon": 1.0, "proximity": -0.5, "self_proximity": 0.0,
                      "hold": 0.0, "arrival_speed": 0.0, "tracking": 0.0, "progress": 0.0},
    "min_obstacles": 1, "max_obstacles": 3, "obstacle_radius": [0.03, 0.06], "obstacle_half_length": [0.04, 0.1],
    "capsule_probability": 0.5, "obstacle_path_offset": 0.06, "obstacle_path_span": [0.3, 0.7],
    "obstacle_margin": 0.03, "clearance_obs_scale": 0.2, "link_clearance_obs": True, "proximity_margin": 0.05,
    "proximity_fade": 0.1, "sample_candidates": 8, "obstacle_candidates": 16, "mass_scale": None,
    "damping_scale": None, "armature_scale": None, "gain_scale": None, "action_delay": [0, 0], "action_noise": 0.0,
    "obs_noise": {"qpos": 0.0, "qvel": 0.0, "target": 0.0, "obstacles": 0.0}, "history": 1, "track_bank": None,
    "track_lookahead": [1, 2, 4, 8], "track_feedforward": False, "track_fade": None, "track_residual": 1.0,
}
# ... and what an arm_track run's holds differently
FLAT_TRACK = {**FLAT_OBSTACLES, "name": "arm_track", "target_fine_scale": 0.05, "self_guard": None,
              "reward_scales": {**FLAT_OBSTACLES["reward_scales"], "tracking": -5.0, "progress": 2.0},
              "track_bank": "banks/arm_track.npz", "track_feedforward": True, "track_fade": 10}


def _built(env: dict):
    return envs.make_config(env["name"], **{k: v for k, v in env.items() if k != "name"})


def _as_recorded(preset):
    """A preset as an older run recorded it: the AUBO's speed limits and ACM
    written out, where today's preset reads them off the arm (None)."""
    return dataclasses.replace(preset, velocity_limits=(3.14,) * 3 + (2.6,) * 3,
                               self_collision=dataclasses.replace(preset.self_collision, acm="aubo_i5"))


def test_a_flat_env_config_is_the_same_task_grouped():
    assert set(FLAT_KEYS) <= set(FLAT_OBSTACLES) and is_flat(FLAT_OBSTACLES)
    grouped = nested(FLAT_OBSTACLES)
    assert grouped["family"] == "reach" and grouped["obstacles"]["max_count"] == 3
    assert grouped["pose_margin"] == 0.03 and grouped["self_collision"] == {
        "enabled": True, "acm": "aubo_i5", "margin": 0.005, "clearance_obs": False, "proximity_margin": 0.01,
        "guard": 0.005}
    # no track group in the reach family, and no tracking terms
    assert "track" not in grouped and "tracking" not in grouped["reward_scales"]
    recorded = _as_recorded(envs.make_config("arm_reach_obstacles"))
    assert _built(grouped) == recorded
    assert envs.from_config(recorded).velocity_limits == envs.make("arm_reach_obstacles").velocity_limits
    track = nested(FLAT_TRACK)
    assert track["family"] == "track" and track["track"]["bank"] == "banks/arm_track.npz"
    assert _built(track) == _as_recorded(envs.make_config("arm_track"))
    assert nested(grouped) is grouped and not is_flat(grouped)  # grouped stays as it is


def test_a_flat_run_directory_loads_and_resumes_grouped(tmp_path):
    # the older layout: flat env settings, the run's length at the top, a physics node
    cfg = {"seed": 0, "total_env_steps": 1e5, "run_name": "old", "runs_dir": str(tmp_path), "env": FLAT_OBSTACLES,
           "physics": {"backend": FLAT_OBSTACLES["physics"], "constraints": False}}
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    loaded = read_config(tmp_path / "old")
    assert to_dict(loaded)["env"] == to_dict(from_dict({"env": nested(FLAT_OBSTACLES)}))["env"]
    assert loaded.ppo.total_env_steps == 1e5
    # resume reads the same layout: its keys are the grouped ones
    with pytest.raises(ValueError, match=r"env.obstacles.max_count \(run: 3, given: 2\)"):
        resume_config([f"resume={tmp_path / 'old'}", "env.obstacles.max_count=2"])
