name: separate_heads
options:
  cartesian_step: 0.03  # metres per step at |arg| = 1
  damping: 0.05
  hidden: [32]
  init_log_std: 0.0
