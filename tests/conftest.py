import os

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import jax
import pytest

from armjax import envs


def pytest_collection_modifyitems(items):
    # longest first: with `-n` workers (addopts) the notebooks, which take
    # minutes each, start at once instead of last (stable: ties keep order)
    items.sort(key=lambda item: "test_notebooks.py::test_notebook_executes" not in item.nodeid)


@pytest.fixture(scope="session")
def reach_env():
    return envs.make("arm_reach", physics="mujoco")


@pytest.fixture(scope="session")
def obstacle_env():
    return envs.make("arm_reach_obstacles", physics="mujoco")


@pytest.fixture(scope="session")
def key():
    return jax.random.PRNGKey(0)
