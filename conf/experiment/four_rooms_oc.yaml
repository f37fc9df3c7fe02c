# @package _global_
# Option-critic on Four Rooms (Bacon et al. 2017, Sec. 5.1): 4 options, epsilon-greedy policy
# over options, the goal moves into the lower-right room after env.factory.goal_change_every
# episodes. examples/four_rooms.py compares it with experiment=four_rooms_ppo.
defaults:
  - override /algo: oc
  - override /env: four_rooms
  - override /stage: single
total_frames: 200_000
algo:
  n_options: 4
  hidden: [64, 64]
  lr: 1.0e-3
  critic_lr: 1.0e-3
  max_grad_norm: 1.0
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
