# Reach anywhere: each episode starts from a random configuration of the whole
# joint range (clear of the table and of itself, end effector above 10 cm)
# and reaches the end-effector position of another such configuration; it
# succeeds only by arriving and staying (success.mode: settle).
# Trainer settings: experiment/arm_reach_workspace.yaml.
name: arm_reach_workspace
start_region: full
target_region: full
success: {mode: settle}
# the longest move is one joint across its whole range: 6.1 rad at 2.6-3.14
# rad/s takes 97-117 control steps; 200 steps (4 s) leave room to brake and
# for the 10 settle steps
episode_length: 200
# about a quarter of uniform full-range configurations are valid poses: 64
# candidates fail about once in 10^8
sample_candidates: 64
# a crash must never pay: the distance penalty of the skipped steps, and a
# large one-off cost; each slow step within the radius pays, so that the
# 10-step streak a settle needs is learnt step by step; links within 1 cm of
# each other cost (self-collisions are most of the remaining failures)
reward_scales: {collision: -50.0, collision_horizon: 1.0, hold: 0.5, self_proximity: -0.5}
# the penalty alone leaves 2-5 self-collisions in 1000 episodes: a command
# that would bring two links within 5 mm of each other, and closer than now,
# is held (benchmarks/results/choices.md)
self_collision: {guard: 0.005}
# the end-effector-to-target vector at centimetre scale: settling within 2 cm
# needs it resolved where the workspace-scaled one is nearly zero
target_fine_scale: 0.05
