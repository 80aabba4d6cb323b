# MuJoCo XLA, impl="jax", compiled with jit + vmap
backend: mjx
