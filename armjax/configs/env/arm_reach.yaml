# Reach a random target within 2 cm: the ReachConfig defaults
# (armjax/envs/reach/config.py), with the workspace tasks' guard: a command
# that would bring two links within 5 mm of each other, and closer than they
# are, is held. Trainer settings: experiment/arm_reach.yaml.
name: arm_reach
self_collision: {guard: 0.005}
