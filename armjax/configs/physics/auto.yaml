# @package env
# chain wherever it can simulate the model; else mujoco on a CPU, mjx on a GPU/TPU
physics: auto
