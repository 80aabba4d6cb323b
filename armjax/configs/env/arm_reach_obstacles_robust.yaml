# arm_reach_obstacles with the sim-to-real gap on (armjax/envs/reach/sim_to_real.py):
# randomized dynamics per episode, 0-2 control steps of action delay, action
# and observation noise, two stacked observation frames so the policy sees
# where its delayed commands are going.
# Trainer settings: experiment/arm_reach_obstacles_robust.yaml.
defaults:
  - arm_reach_obstacles
  - _self_
name: arm_reach_obstacles_robust
# a wider safety margin, kept up to the target
obstacles: {proximity_margin: 0.08}
proximity_fade: 0.0
robust:
  mass_scale: [0.8, 1.2]
  damping_scale: [0.5, 2.0]
  armature_scale: [0.5, 2.0]
  gain_scale: [0.8, 1.2]
  action_delay: [0, 2]
  action_noise: 0.05
  obs_noise: {qpos: 0.005, qvel: 0.05, target: 0.005, obstacles: 0.005}
  history: 2
# arm_reach_obstacles' self-collision guard is untried on this task
self_collision: {guard: null}
