# @package _global_
# Trainer settings of arm_reach_obstacles_workspace: the workspace recipe.
defaults:
  - arm_reach_workspace
  - _self_
