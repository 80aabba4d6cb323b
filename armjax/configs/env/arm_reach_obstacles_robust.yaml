# @package _global_
# arm_reach_obstacles with the sim-to-real gap on (armjax/envs/robust.py):
# randomized dynamics per episode, 0-2 control steps of action delay, action
# and observation noise, two stacked observation frames. Same curriculum as
# arm_reach_obstacles; a longer, gentler schedule and a wider safety margin
# (measured, seed 0, 1000 held-out scenes under benchmarks/robustness.py's
# perturbed dynamics: 30M steps at lr 1e-3 with a 5 cm margin gave 92.3%
# success / 4.8% collisions; these settings 93.0% / 4.4%). Three 30M-step
# continuations of this run reach 95.6% / 2.8% (130M steps in all):
#   python train.py env=arm_reach_obstacles_robust init_from=runs/<previous>
#     curriculum=none total_env_steps=30e6 ppo.learning_rate=LR [SAFETY]
# with LR 2.5e-4, then 2e-4 and 1.5e-4 with SAFETY =
# env.reward_scales.proximity=-1.0 env.reward_scales.collision=-75.
defaults:
  - override /ppo: arm_reach_obstacles
  - override /curriculum: obstacles
total_env_steps: 40e6
ppo:
  anneal_lr: true
  learning_rate: 5.0e-4
env:
  name: arm_reach_obstacles_robust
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
  proximity_margin: 0.08
  proximity_fade: 0.0
  sample_candidates: 8
  mass_scale: [0.8, 1.2]
  damping_scale: [0.5, 2.0]
  armature_scale: [0.5, 2.0]
  gain_scale: [0.8, 1.2]
  action_delay: [0, 2]
  action_noise: 0.05
  obs_noise: {qpos: 0.005, qvel: 0.05, target: 0.005, obstacles: 0.005}
  history: 2
