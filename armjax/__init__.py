"""armjax: massively parallel PPO for 6-axis robot arms in MuJoCo, in JAX."""

import os

# MuJoCo picks its OpenGL platform when it is first imported; headless EGL
# rendering (videos, notebook frames) needs the choice made before that.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
