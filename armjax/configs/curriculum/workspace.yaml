# The reach region widened from near home to the whole joint range: start and
# goal configurations are drawn from home + scale × (uniform − home). A stage
# is passed at 25 % rolling training success: settling is judged under the
# exploration noise of training, which keeps training success far below the
# deterministic policy's (benchmarks/results/choices.md).
stages:
  - {workspace_scale: 0.25}
  - {workspace_scale: 0.5}
  - {workspace_scale: 0.75}
  - {workspace_scale: 1.0}
threshold: 0.25
