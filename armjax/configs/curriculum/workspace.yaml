# The reach region widened from near home to the whole joint range: start and
# goal configurations are drawn from home + scale × (uniform − home). A stage
# is passed at 90 % rolling training success.
stages:
  - {workspace_scale: 0.25}
  - {workspace_scale: 0.5}
  - {workspace_scale: 0.75}
  - {workspace_scale: 1.0}
