# arm_reach_workspace among 1-3 obstacles, placed as arm_reach_obstacles
# places them: near the straight start-target line, clear of both poses.
# Trainer settings: experiment/arm_reach_obstacles_workspace.yaml.
defaults:
  - arm_reach_obstacles
  - _self_
name: arm_reach_obstacles_workspace
start_region: full
target_region: full
success: {mode: settle}
episode_length: 200
sample_candidates: 64
# the settle recipe of arm_reach_workspace (benchmarks/results/choices.md)
reward_scales: {hold: 0.5}
target_fine_scale: 0.05
# arm_reach_obstacles' self-collision guard is untried on this task
self_collision: {guard: null}
