# Reach a random target within 2 cm: the ReachConfig defaults
# (armjax/envs/reach/config.py). Trainer settings: experiment/arm_reach.yaml.
name: arm_reach
