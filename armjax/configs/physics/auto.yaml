# chain on a CPU (mujoco where chain cannot simulate the model), mjx on a GPU/TPU
backend: auto
