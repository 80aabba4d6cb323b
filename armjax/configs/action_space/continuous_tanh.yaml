name: continuous_tanh
options:
  init_log_std: 0.0
