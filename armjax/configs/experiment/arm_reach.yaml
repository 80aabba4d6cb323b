# @package _global_
# Trainer settings of arm_reach: the PPOConfig defaults (armjax/ppo/config.py),
# which are chosen for wall-clock time to 98 % success on a 2-core CPU, with
# minibatches stratified by time (one sort of num_envs keys an epoch instead of
# two of every step's; benchmarks/results/choices.md).
ppo:
  shuffle: strata
