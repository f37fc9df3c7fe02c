# Flat PPO baseline: TorchRL ClipPPOLoss + GAE with the same network sizes as PPOC.
name: ppo
hidden: [128, 128]
distribution: tanh_normal
lr: 3.0e-4
critic_lr: 5.0e-4
gamma: 0.99
lmbda: 0.95
epochs: 10
minibatch_size: 256
max_grad_norm: 0.5
loss:
  _target_: torchrl.objectives.ClipPPOLoss
  _partial_: true
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  normalize_advantage: true
