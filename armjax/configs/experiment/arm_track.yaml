# @package _global_
# Trainer settings of arm_track: the obstacle task's trunks and annealed
# learning rate, no curriculum (the plan already leads round the obstacles).
defaults:
  - override /curriculum: none
total_env_steps: ${armjax.per_backend:${physics.backend},10e6,20e6}
ppo:
  hidden: [128, 128]
  anneal_lr: true
  num_envs: ${armjax.per_backend:${physics.backend},1024,2048}
  max_reset_fraction: ${armjax.per_backend:${physics.backend},0.125,1.0}
