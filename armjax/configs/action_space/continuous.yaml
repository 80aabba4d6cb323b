name: continuous
options:
  init_log_std: 0.0
