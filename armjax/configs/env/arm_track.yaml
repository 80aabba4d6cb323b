# Track a planned trajectory among 1-3 obstacles: the bottom layer of the
# planner-guided stack (the track family: armjax/envs/track/). Scenes come
# from a bank planned ahead (IK on the Cartesian target, OMPL, a B-spline
# timed by TOPP-RA):
#   python -m armjax plan bank -o banks/arm_track.npz
# The policy sees the plan's joint targets 1, 2, 4 and 8 steps ahead; its
# action is added to the plan's own next increment (a zero action replays the
# plan) and fades out once the plan has ended. It is paid for staying on the
# plan and for progress along it, besides the obstacle task's terms.
# Trainer settings: experiment/arm_track.yaml. Each setting below was measured
# on the 1000 held-out scenes (benchmarks/results/choices.md).
defaults: [arm_reach_obstacles]
name: arm_track
family: track
track:
  bank: banks/arm_track.npz
  feedforward: true
  fade: 10
# tracking -5: the distance term no longer pays for cutting the plan's corners
reward_scales: {tracking: -5.0, progress: 2.0}
# the end-effector-to-target vector at centimetre scale: without it the
# policy ends 2-3 cm off held-out targets
target_fine_scale: 0.05
# arm_reach_obstacles' self-collision guard is untried on this task
self_collision: {guard: null}
