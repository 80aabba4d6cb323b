"""armjax: massively parallel PPO for 6-axis robot arms in MuJoCo, in JAX."""

import ctypes.util
import os

# MuJoCo picks its OpenGL platform when it is first imported, so headless EGL
# rendering (videos, notebook frames) must be chosen before that; where no EGL
# library exists (some GPU images), choosing it would make `import mujoco` fail.
if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("EGL"):
    os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
