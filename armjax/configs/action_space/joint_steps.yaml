name: joint_steps
options:
  step: 1.0  # fraction of a joint's largest step
