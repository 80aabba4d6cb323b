# Obstacles phased in: reach first, then small obstacles away from the path,
# then the full task (1-3 obstacles, full size, near the path). A stage is
# passed at 90% rolling training success (stochastic policy); task parameters
# a stage leaves out keep the env config's values (armjax/curriculum.py).
threshold: 0.9
window: 10
min_iterations: 10
stages:
  - {min_obstacles: 0, max_obstacles: 0}
  - {min_obstacles: 1, max_obstacles: 1, obstacle_scale: 0.5, obstacle_path_offset: 0.12}
  - {min_obstacles: 1, max_obstacles: 2, obstacle_scale: 0.75, obstacle_path_offset: 0.09}
  - {min_obstacles: 1, max_obstacles: 3}
