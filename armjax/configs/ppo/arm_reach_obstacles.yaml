# PPO for the obstacle tasks: arm_reach's settings with 128-128 trunks (the
# env presets add a linearly annealed learning rate over their 30M steps).
# Measured on the 2-core CPU (seed 0, 12M env steps, constant lr): 64-64
# trunks (with the curriculum) ended at 89.6% deterministic success / 4.8%
# collisions; 128-128 at 96.6% / 2.2% (eval seed 12345) and 94.5% / 2.4% on
# the held-out scene set. Avoiding obstacles with every link is a harder
# function of the observation than reaching is.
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
hidden: [128, 128]
activation: tanh
shared_trunk: false
normalize_observations: true
normalize_advantages: true
reward_scaling: false
bootstrap_truncation: true
max_reset_fraction: 0.125
ratio: joint
