# @package _global_
# Trainer settings of arm_reach_obstacles_robust: the obstacle recipe with a
# longer, gentler schedule. Continuations (init_from=, lower learning rates)
# are listed in benchmarks/results/REPORT.md's robustness section.
defaults:
  - arm_reach_obstacles
  - _self_
ppo:
  total_env_steps: 40e6
  learning_rate: 5.0e-4
