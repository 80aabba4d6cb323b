# @package _global_
# Trainer settings of arm_track: the obstacle task's trunks and annealed
# learning rate, no curriculum (the plan already leads round the obstacles).
defaults:
  - override /curriculum: none
ppo:
  total_env_steps: ${armjax.per_backend:${env.physics},10e6,20e6}
  hidden: [128, 128]
  anneal_lr: true
  num_envs: ${armjax.per_backend:${env.physics},1024,2048}
  max_reset_fraction: ${armjax.per_backend:${env.physics},0.125,1.0}
