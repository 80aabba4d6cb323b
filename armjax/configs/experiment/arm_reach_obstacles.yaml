# @package _global_
# Trainer settings of arm_reach_obstacles: 128-128 trunks (avoiding
# obstacles with every link is a harder function of the observation than
# reaching), the obstacle curriculum and a linearly annealed learning rate.
# Under MJX twice the samples per iteration at about the same GPU time: the
# same number of PPO iterations on either backend.
defaults:
  - override /curriculum: obstacles
ppo:
  total_env_steps: ${armjax.per_backend:${env.physics},30e6,60e6}
  hidden: [128, 128]
  anneal_lr: true
  num_envs: ${armjax.per_backend:${env.physics},1024,2048}
  # MJX resets every env each step instead of a compacted batch: each
  # compacted size is another compile of the reset
  max_reset_fraction: ${armjax.per_backend:${env.physics},0.125,1.0}
