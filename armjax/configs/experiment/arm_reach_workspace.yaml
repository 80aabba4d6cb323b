# @package _global_
# Trainer settings of arm_reach_workspace: wider trunks for a policy that
# must know the whole workspace, the workspace curriculum, a lower annealed
# learning rate (at 1e-3 the state-dependent σ made updates overshoot and the
# policy collapsed into crashes), a state-dependent exploration σ (a settling
# arm must go quiet at the goal while exploring elsewhere); on a GPU 16 times
# the envs at the same iteration count.
defaults:
  - override /curriculum: workspace
action_space:
  options: {state_std: true}
ppo:
  total_env_steps: ${armjax.per_backend:${env.physics},50e6,800e6}
  hidden: [256, 256]
  anneal_lr: true
  learning_rate: 3e-4
  num_envs: ${armjax.per_backend:${env.physics},1024,16384}
  max_reset_fraction: ${armjax.per_backend:${env.physics},0.125,1.0}
