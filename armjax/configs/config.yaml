# python train.py env=arm_reach [group=option ...] [key=value ...]
# Every setting and its default: armjax/config.py (TrainConfig). The groups
# below hold only what each preset changes; env=<task> also picks
# experiment=<task>, the task's trainer settings.
defaults:
  - train_schema
  - env: arm_reach
  - physics: auto
  - curriculum: none
  - action_space: continuous
  - experiment: arm_reach
  - ppo: null
  - _self_
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

hydra:
  run:
    dir: .
  output_subdir: null
