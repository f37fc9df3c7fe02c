# @package _global_
# Flat PPO baseline on Four Rooms with the same MLP, batch and frame budget as four_rooms_oc.
defaults:
  - override /algo: ppo
  - override /env: four_rooms
  - override /stage: single
total_frames: 200_000
algo:
  hidden: [64, 64]
  lr: 1.0e-3
  critic_lr: 1.0e-3
  epochs: 4
  minibatch_size: 64
  loss:
    entropy_coeff: 0.01
env:
  num_envs: 8
  factory:
    max_steps: 500
    goal_change_every: 1000
collector:
  frames_per_batch: 128
checkpoint:
  every: 200
eval:
  every: 0
