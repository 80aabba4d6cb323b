# The workspace curriculum with the obstacles phased in along it: the reach
# region widens as the obstacles grow and multiply, so no stage meets both a
# new region and new obstacles at full difficulty. Every stage has an
# obstacle (see obstacles.yaml: stages without them taught habits the next
# stage had to unlearn). Passed at 25 % rolling training success, as
# workspace.yaml, because settling is judged under exploration noise.
# An option (curriculum=workspace_obstacles), not the obstacle workspace
# preset's default: on the CPU it gained nothing measurable
# (benchmarks/results/choices.md).
stages:
  - {workspace_scale: 0.25, max_obstacles: 1, obstacle_scale: 0.5}
  - {workspace_scale: 0.5, max_obstacles: 1, obstacle_scale: 0.75}
  - {workspace_scale: 0.75, max_obstacles: 2}
  - {workspace_scale: 1.0}
threshold: 0.25
