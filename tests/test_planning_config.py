"""The planning settings (`armjax/planning/config.py`): pure Python, one
class per setting group under every old import path, errors naming the
full key of `planning.*`."""

import subprocess
import sys

import pytest
from omegaconf import OmegaConf

from armjax.planning import config


def test_the_settings_import_without_ompl_toppra_or_jax():
    """The config schema imports them; the planners' libraries cost seconds and a GPU's memory."""
    script = ("import sys, armjax.planning.config, armjax.planning; "
              "print(sorted(m for m in ('jax', 'ompl', 'toppra', 'scipy', 'numpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]"


def test_every_old_import_path_gives_the_same_class():
    import armjax.planning as planning
    from armjax.planning import bank, checker, ik, planners, stack, trajectory

    assert ik.IKConfig is planning.IKConfig is config.IKConfig
    assert checker.CheckConfig is planning.CheckConfig is config.CheckConfig
    assert planners.OMPLConfig is planning.OMPLConfig is stack.OMPLConfig is config.OMPLConfig
    assert trajectory.SplineConfig is planning.SplineConfig is config.SplineConfig
    assert trajectory.TimingConfig is planning.TimingConfig is stack.TimingConfig is config.TimingConfig
    assert bank.BankConfig is stack.BankConfig is config.BankConfig
    assert list(planners.PLANNERS) == list(config.PLANNER_NAMES)
    assert planning.solve_ik is ik.solve_ik and planning.planners is planners
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        planning.nope  # noqa: B018


@pytest.mark.parametrize("make, message", [
    (lambda: config.OMPLConfig(planner="X"),
     "planning.ompl.planner='X'; choose one of RRTConnect, RRTstar, InformedRRTstar, BITstar"),
    (lambda: config.OMPLConfig(motion_batch=48), "planning.ompl.motion_batch=48: must be a power of two"),
    (lambda: config.IKConfig(restarts=4), "planning.ik.solutions=8: must be <= planning.ik.restarts=4"),
    (lambda: config.IKConfig(iterations=2.5), "planning.ik.iterations=2.5: must be an integer"),
    (lambda: config.SplineConfig(spacings=(0.3, 0.0)), r"planning.spline.spacings=\[0.3, 0.0\]"),
    (lambda: config.TimingConfig(acceleration=0.0), "planning.timing.acceleration=0.0: must be > 0"),
    (lambda: config.PlanningConfig(workers=0), "planning.workers=0: must be >= 1"),
    (lambda: config.PlanningConfig(scenes=0), "planning.scenes=0: must be >= 1"),
])
def test_bad_settings_name_their_full_key(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_the_tree_is_a_structured_config_and_plans_as_a_bank():
    """OmegaConf (Hydra's schema) takes the tree as it is, and builds it back."""
    given = config.PlanningConfig(ompl=config.OMPLConfig(planner="BITstar"), timing=config.TimingConfig(acceleration=4.0))
    built = OmegaConf.to_object(OmegaConf.structured(given))
    assert built == given and isinstance(built.timing, config.TimingConfig)
    bank = built.bank
    assert (bank.ik, bank.ompl, bank.spline, bank.timing, bank.seed) == (built.ik, built.ompl, built.spline,
                                                                       built.timing, built.ik_seed)
    assert bank.ompl.planner == "BITstar"
