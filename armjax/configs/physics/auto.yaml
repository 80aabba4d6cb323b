# mujoco on a CPU, mjx on a GPU/TPU
backend: auto
