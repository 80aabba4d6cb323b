# @package env
# MuJoCo XLA, impl="jax", compiled with jit + vmap
physics: mjx
