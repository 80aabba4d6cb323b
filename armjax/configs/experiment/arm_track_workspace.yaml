# @package _global_
# Trainer settings of arm_track_workspace: arm_track's, with the longer
# episodes' samples (twice the steps on the CPU).
defaults:
  - arm_track
  - _self_
ppo:
  total_env_steps: ${armjax.per_backend:${env.physics},20e6,200e6}
