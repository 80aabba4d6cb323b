# @package _global_
# Reach among 1-3 obstacles; a collision ends the episode.
# Shipped: the obstacle curriculum, a linearly annealed learning rate, the
# proximity term faded within 10 cm of the target; 1024 envs x 30M env steps
# on the CPU, 2048 x 60M (the same 1831 PPO iterations) under MJX.
# Measured (1000 held-out scenes, success / collisions; per-seed tables from
# benchmarks/obstacles.py in benchmarks/results/REPORT.md): 2-core CPU,
# eighteen runs 97.1-99.0% / 0.4-1.7% (mean 98.1% / 0.9%), whole command
# 693-832 s for four on an Intel VM, 1272 s on a slower AMD EPYC VM; one
# H100, 2048 envs, nine runs 98.4-99.3% / 0.5-1.0%, whole
# command 92-102 s (the last five). 1024 envs on the H100 (seeds 0-3):
# 97.9-99.0% / 0.5-1.2%.
# Without the fade: CPU 98.2% / 1.1%, 98.6% / 0.5%; H100 / H200 97.4% /
# 1.1-1.3% (timeouts hovering 3-4 cm from targets that lie inside the
# margin: 7-15 per 1000). 12M steps without annealing: 92.5-94.5% / 2.4-2.8%.
defaults:
  - override /ppo: arm_reach_obstacles
  - override /curriculum: obstacles
# MJX: twice the samples per iteration at about the same GPU time
total_env_steps: ${armjax.per_backend:${physics.backend},30e6,60e6}
ppo:
  anneal_lr: true
  num_envs: ${armjax.per_backend:${physics.backend},1024,2048}
  # MJX resets every env each step (all 2048 in parallel) instead of a
  # compacted batch: each compacted size is another compile of the reset
  # (one H100, seed 5: training-program compile 48.5 s -> 23.8 s, training
  # 50.5 s -> 53.4 s)
  max_reset_fraction: ${armjax.per_backend:${physics.backend},0.125,1.0}
env:
  name: arm_reach_obstacles
  scene: scene_reach
  ctrl_dt: 0.02
  episode_length: 100
  success_radius: 0.02
  target_region: home
  target_range: 1.0
  min_target_height: 0.1
  init_noise: 0.1
  velocity_limits: [3.14, 3.14, 3.14, 2.6, 2.6, 2.6]
  velocity_obs_scale: 5.0
  joint_limit_fraction: 0.95
  table_height: 0.0
  table_collision: true
  # collision: the horizon term charges a crash the distance penalty of the
  # steps it skips (else crashing early pays: measured, collision rate -> 1.0);
  # -50 and the proximity term make contact clearly worse than a slow reach
  # (measured, 30M steps: -20 gave 1.4% held-out collisions, -50 1.1%)
  reward_scales: {distance: -2.0, success: 10.0, collision: -50.0, action_rate: -0.1,
    joint_limit: -0.5, collision_horizon: 1.0, proximity: -0.5}
  min_obstacles: 1
  max_obstacles: 3
  obstacle_radius: [0.03, 0.06]
  obstacle_half_length: [0.04, 0.1]
  capsule_probability: 0.5
  obstacle_path_offset: 0.06
  obstacle_path_span: [0.3, 0.7]
  obstacle_margin: 0.03
  clearance_obs_scale: 0.2
  link_clearance_obs: true
  proximity_margin: 0.05
  proximity_fade: 0.1
  sample_candidates: 8
