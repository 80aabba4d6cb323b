import os

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import jax
import pytest

from armjax import envs


@pytest.fixture(scope="session")
def reach_env():
    return envs.make("arm_reach", physics="mujoco")


@pytest.fixture(scope="session")
def obstacle_env():
    return envs.make("arm_reach_obstacles", physics="mujoco")


@pytest.fixture(scope="session")
def key():
    return jax.random.PRNGKey(0)
