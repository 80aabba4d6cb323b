# Reach among 1-3 obstacles; a collision ends the episode.
# Trainer settings: experiment/arm_reach_obstacles.yaml.
name: arm_reach_obstacles
obstacles:
  min_count: 1
  max_count: 3
  # each link's clearance, so the policy need not infer from joint angles
  # which link is close
  link_clearance_obs: true
# the horizon term charges a crash the distance penalty of the steps it
# skips, else crashing early pays; -50 and the proximity term make contact
# clearly worse than a slow reach
reward_scales: {collision: -50.0, collision_horizon: 1.0, proximity: -0.5}
# a goal pose may lie inside the proximity margin: fade the term there
proximity_fade: 0.1
# a command that would bring two links within 5 mm of each other, and closer
# than now, is held (benchmarks/results/choices.md: no self-collision left,
# and fewer collisions in all)
self_collision: {guard: 0.005}
