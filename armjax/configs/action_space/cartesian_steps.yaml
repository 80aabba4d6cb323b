name: cartesian_steps
options:
  step: 0.015  # metres per step
  damping: 0.05
