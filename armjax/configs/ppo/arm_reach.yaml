# Shipped defaults for arm_reach, chosen for wall-clock time to 98% success on
# a 2-core CPU, where the PPO update, not the physics, sets the pace.
# Measured there (MuJoCo C backend, seed 0): 1024 envs x 16-step rollouts,
# 4 epochs x 8 minibatches, separate 64-64 tanh trunks, lr 1e-3 -> ~50k env
# steps/s end to end, 98% training success after ~1.0M env steps (~20 s after
# a ~7 s compile). Wider nets (256-128) or more epochs cost more per step than
# they save in steps on the CPU; on a GPU raise num_envs (16384+) instead.
num_envs: 1024
rollout_length: 16
num_epochs: 4
num_minibatches: 8
learning_rate: 1.0e-3
anneal_lr: false
gamma: 0.99
gae_lambda: 0.95
clip_eps: 0.2
value_clip_eps: null
value_coef: 0.5
entropy_coef: 0.0
max_grad_norm: 0.5
hidden: [64, 64]
activation: tanh
shared_trunk: false
normalize_observations: true
normalize_advantages: true
reward_scaling: false
bootstrap_truncation: true
max_reset_fraction: 0.125
ratio: joint
