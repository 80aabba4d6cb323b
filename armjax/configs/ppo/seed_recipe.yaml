# The PPO settings of the PyBullet write-up this project grew from.
num_envs: 64
rollout_length: 128
num_epochs: 10
num_minibatches: 32        # minibatch 256
learning_rate: 3.0e-4
entropy_coef: 0.01
hidden: [256, 128]
shared_trunk: true
