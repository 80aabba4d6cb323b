"""A user's own arm through `robot=`: a URDF is converted once (cached by
content), placed in the task's scene, its ACM computed once, and trained
with nothing else set; bad models are one clear error."""

from __future__ import annotations

import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

from armjax import config, envs, robots

URDF = Path(__file__).resolve().parent / "urdf" / "ur5e_like.urdf"


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    path = tmp_path_factory.mktemp("robots")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ARMJAX_ROBOT_CACHE", str(path))
        yield path


@pytest.fixture(scope="module")
def arm(cache, tmp_path_factory):
    # a copy outside the repository: a user's file, in a folder of their own
    urdf = tmp_path_factory.mktemp("user") / "my_arm.urdf"
    shutil.copy(URDF, urdf)
    return urdf


def test_a_urdf_trains_with_robot_set_and_nothing_else(arm, cache):
    cfg = config.compose([f"robot={arm}", "physics=mujoco"])
    assert cfg.env.robot == str(arm) and cfg.env.velocity_limits is None
    env = config.build(cfg, devices=1)[0]
    assert env.velocity_limits == (3.14,) * 6  # the URDF's <limit velocity=...>
    assert env.model.body("target").mocapid[0] >= 0 and env.model.nu == 6  # the task's scene around the arm
    # converted once, its ACM computed once: both kept in the cache, the user's folder untouched
    converted = list(cache.glob("my_arm-*/my_arm.xml"))
    assert len(converted) == 1 and (converted[0].parent / "my_arm.acm.json").is_file()
    assert sorted(p.name for p in arm.parent.iterdir()) == ["my_arm.urdf"]
    stamp = converted[0].stat().st_mtime_ns
    again = envs.make("arm_reach", robot=str(arm), physics="mujoco")
    assert converted[0].stat().st_mtime_ns == stamp and again.self_collision.pairs == env.self_collision.pairs
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    state = jax.jit(env.step)(state, np.zeros(6, np.float32))
    assert np.isfinite(np.asarray(state.obs)).all()


def test_an_edited_urdf_is_converted_again(arm, cache, tmp_path):
    edited = tmp_path / "my_arm.urdf"
    edited.write_text(arm.read_text().replace('velocity="3.14"', 'velocity="2.0"', 1))
    # the original converted here too: xdist may run this test on a worker that never saw the first
    original = envs.make("arm_reach", robot=str(arm), physics="mujoco")
    env = envs.make("arm_reach", robot=str(edited), physics="mujoco")
    assert original.velocity_limits[0] == 3.14 and env.velocity_limits[0] == 2.0
    assert len(list(cache.glob("my_arm-*"))) == 2


def test_the_report_names_what_armjax_reads_off_the_arm(arm, capsys):
    from armjax.cli import robot

    assert robot.main([str(arm)]) == 0
    out = capsys.readouterr().out
    for text in ("6 joints", "shoulder_pan_joint", "3.14 rad/s", "collision capsules: 6", "link pairs checked",
                 "physics=chain: simulates it"):
        assert text in out


@pytest.mark.parametrize("robot, message", [
    ("nope", r"env.robot='nope': choose a shipped arm \(aubo_i5"),
    ("/no/such/arm.urdf", r"env.robot='/no/such/arm.urdf': no such file"),
])
def test_a_bad_robot_is_one_clear_error(robot, message):
    with pytest.raises((ValueError, FileNotFoundError), match=message):
        envs.make("arm_reach", robot=robot, physics="mujoco")


def test_a_model_without_speeds_asks_for_them(cache, tmp_path):
    xml = tmp_path / "arm.xml"
    xml.write_text(robots.arm_file("aubo_i5").read_text().split("<custom>")[0]
                   + robots.arm_file("aubo_i5").read_text().split("</custom>")[1])
    with pytest.raises(ValueError, match="records none .* set env.velocity_limits"):
        envs.make("arm_reach", robot=str(xml), physics="mujoco")
    env = envs.make("arm_reach", robot=str(xml), physics="mujoco", velocity_limits=(1.0,) * 6,
                    self_collision={"acm": "aubo_i5"})
    assert env.velocity_limits == (1.0,) * 6
