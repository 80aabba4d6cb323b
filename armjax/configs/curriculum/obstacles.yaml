# Obstacles phased in: one small obstacle, then one or two at 3/4 size, then
# the full task (1-3 full-size obstacles). Stages stay near the target task
# on purpose: a first stage without obstacles, or with obstacles pushed away
# from the path, taught habits the next stage had to unlearn. A stage is
# passed at 90 % rolling training success (stochastic policy); task
# parameters a stage leaves out keep the env config's values
# (armjax/curriculum.py).
stages:
  - {min_obstacles: 1, max_obstacles: 1, obstacle_scale: 0.5}
  - {min_obstacles: 1, max_obstacles: 2, obstacle_scale: 0.75}
  - {min_obstacles: 1, max_obstacles: 3}
