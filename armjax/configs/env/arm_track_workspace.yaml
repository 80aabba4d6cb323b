# arm_track over the whole workspace: the bottom layer of the planner-guided
# stack on arm_reach_obstacles_workspace's scenes (random collision-free
# start and goal anywhere in the joint range, 1-3 obstacles), settling at the
# goal. Its bank:
#   python -m armjax plan bank -o banks/arm_track_workspace.npz env=arm_reach_obstacles_workspace
# Trainer settings: experiment/arm_track_workspace.yaml.
defaults: [arm_track]
name: arm_track_workspace
track: {bank: banks/arm_track_workspace.npz}
start_region: full
target_region: full
success: {mode: settle}
# the workspace task's horizon (arm_reach_workspace.yaml): the planned
# trajectories take 60 steps at p50, 128 at p99; 1 in 8192 is cut at 200
episode_length: 200
sample_candidates: 64
# each slow step within the radius pays (the settle recipe of
# arm_reach_workspace); links within 1 cm of each other cost
reward_scales: {hold: 0.5, self_proximity: -0.5}
# arm_reach_workspace's guard: commands into the arm itself are held
self_collision: {guard: 0.005}
