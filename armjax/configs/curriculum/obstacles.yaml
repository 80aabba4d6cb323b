# Obstacles phased in: one small obstacle, then one or two at 3/4 size, then
# the full task (1-3 full-size obstacles). Stages stay near the target task
# on purpose: a first stage without obstacles, or with obstacles pushed away
# from the path, taught habits the next stage had to unlearn (measured:
# success fell from 0.90 to 0.48 at the switch). A stage is passed at 90%
# rolling training success (stochastic policy); task parameters a stage
# leaves out keep the env config's values (armjax/curriculum.py).
threshold: 0.9
window: 10
min_iterations: 10
stages:
  - {min_obstacles: 1, max_obstacles: 1, obstacle_scale: 0.5}
  - {min_obstacles: 1, max_obstacles: 2, obstacle_scale: 0.75}
  - {min_obstacles: 1, max_obstacles: 3}
# Measured (2-core CPU, seed 0, 128-128 trunks, 1000 held-out scenes): with
# 12M env steps it ended at 92.5% success / 2.8% collisions, against 94.5% /
# 2.4% without it; with 30M annealed steps (the shipped schedule) it reached
# the last stage at 2.5M steps and ended at 98.2% / 1.1%.
