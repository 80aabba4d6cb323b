import os

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

# XLA:CPU compiles fast and optimizes little: almost every program of the
# suite runs once or for a few short iterations, so its compile is what it
# costs. The elemental emitters (as armjax.evaluate compiles its one-shot
# evaluation) at LLVM -O1 cut a third to a half of XLA's compile time: the
# same HLO and outcomes, a float's last bits may differ from a default compile.
# (-O0 with them would be quicker still, but vmapped steps and vector_step
# then differ in their last bits, which tests/test_env.py checks they do not.)
# Set before JAX starts, and in the environment, so that train.py
# subprocesses and notebook kernels compile the same way and share the
# suite's compile cache with it. ARMJAX_TEST_XLA=default: XLA's defaults.
if os.environ.get("ARMJAX_TEST_XLA") != "default":
    fast = "--xla_cpu_use_fusion_emitters=false --xla_backend_optimization_level=1"
    os.environ["XLA_FLAGS"] = f"{fast} {os.environ.get('XLA_FLAGS', '')}".strip()  # the caller's flags win

import jax
import numpy as np
import pytest

from armjax import envs
from armjax.compile_cache import enable_compile_cache
from armjax.envs.track import bank as track


def pytest_collection_modifyitems(items):
    # longest first: with `-n` workers (addopts) the notebooks, which take
    # minutes each, start at once instead of last (stable: ties keep order)
    items.sort(key=lambda item: "test_notebooks.py::test_notebook_executes" not in item.nodeid)


@pytest.fixture(scope="session", autouse=True)
def compile_cache(tmp_path_factory):
    """One JAX compile cache for the whole suite, empty at its start (the
    suite's time does not depend on what earlier runs left in ~/.cache) and
    shared by the xdist workers: every training, in process or not, whose
    config keeps the default `compile_cache` compiles a program another test
    already compiled from the cache (programs without MuJoCo C's host call)."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    path = root / "jax-cache"
    path.mkdir(exist_ok=True)
    os.environ["ARMJAX_COMPILE_CACHE"] = str(path)
    # in this process too: a test that compiles what a training (here or in
    # a subprocess) compiled loads it
    enable_compile_cache(str(path))
    return str(path)


@pytest.fixture(scope="session")
def reach_env():
    return envs.make("arm_reach", physics="mujoco")


@pytest.fixture(scope="session")
def obstacle_env():
    return envs.make("arm_reach_obstacles", physics="mujoco")


@pytest.fixture(scope="session")
def state_at():
    """`state_at(env, qpos, target)`: a first state of `env` with the arm at
    rest at `qpos` (its targets there too) and the target moved to `target`."""
    import jax.numpy as jnp

    def make(env, qpos, target):
        s = env.reset(jax.random.PRNGKey(0))
        phys = s.physics.replace(qpos=jnp.asarray(qpos, jnp.float32), ctrl=jnp.asarray(qpos[:6], jnp.float32),
                                 qvel=jnp.zeros(6))
        ee = env.chain.ee_pos(phys.qpos)
        return s.replace(physics=phys, info={**s.info, "target": jnp.asarray(target, jnp.float32), "prev_ee": ee})

    return make


@pytest.fixture(scope="session")
def key():
    return jax.random.PRNGKey(0)


@pytest.fixture(scope="session")
def track_env(tmp_path_factory):
    """arm_track on a tiny bank of two planned scenes (straight lines from zero)."""
    n, t, slots = 2, 12, 3
    ramp = np.linspace(0.0, 1.0, t)[None, :, None] * np.array([[0.3, -0.2, 0.25, 0.1, -0.3, 0.2]])[:, None, :]
    path = np.concatenate([ramp, -ramp])
    z = np.zeros
    bank = {"start": z((n, 6)), "goal_qpos": path[:, -1], "target": np.full((n, 3), 0.3), "path": path,
            "length": np.full(n, t, np.int32),
            "obstacles": {"center": np.full((n, slots, 3), 0.4), "half_axis": np.full((n, slots, 3), 0.05),
                          "radius": np.full((n, slots), 0.05), "active": np.eye(n, slots, dtype=bool),
                          "capsule": z((n, slots), bool)}}
    file = track.save_bank(tmp_path_factory.mktemp("bank") / "bank.npz", bank)
    return envs.make("arm_track", physics="mujoco", track={"bank": str(file)})


def _plan_config():
    """The stack's planning, its every OMPL run finished: the default 1 s budget
    for all of a plan's runs is the wall clock's, and on a loaded machine fewer
    runs end within it, so the same scene would plan differently."""
    from armjax.planning.bank import BankConfig
    from armjax.planning.planners import OMPLConfig

    return BankConfig(ompl=OMPLConfig(time_limit=60.0))


@pytest.fixture(scope="session")
def plan_config():
    return _plan_config()


@pytest.fixture(scope="session")
def planned(tmp_path_factory):
    """(env, scenes, bank, stats, bank file): four held-out obstacle scenes
    planned by the stack (tests/test_stack.py, tests/test_env_track.py: mark a
    module that uses it `xdist_group("planned")`, so one worker plans them)."""
    from armjax import scenes as scene_sets
    from armjax.planning.bank import plan_bank

    env = envs.make("arm_reach_obstacles")
    scenes = scene_sets.scene_set(env, 4, seed=1)
    bank, stats = plan_bank(env, scenes, _plan_config(), progress=False)
    path = track.save_bank(tmp_path_factory.mktemp("bank") / "bank.npz", bank)
    return env, scenes, bank, stats, path
