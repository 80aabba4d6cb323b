"""armjax: massively parallel PPO for 6-axis robot arms in MuJoCo, in JAX."""

__version__ = "0.1.0"
