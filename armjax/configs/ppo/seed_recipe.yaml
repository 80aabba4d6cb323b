# The PPO settings of the PyBullet write-up this project grew from.
num_envs: 64
rollout_length: 128
num_epochs: 10
num_minibatches: 32        # minibatch 256
learning_rate: 3.0e-4
anneal_lr: false
gamma: 0.99
gae_lambda: 0.95
clip_eps: 0.2
value_clip_eps: null
value_coef: 0.5
entropy_coef: 0.01
max_grad_norm: 0.5
hidden: [256, 128]
activation: tanh
shared_trunk: true
normalize_observations: true
normalize_advantages: true
reward_scaling: false
bootstrap_truncation: true
max_reset_fraction: 0.125
ratio: joint
