# @package _global_
# PPOC on the snake goal task in a few minutes on 2 cores (the README's main job): 8 snakes,
# the quick curriculum, Table II domain randomisation, small MLPs, every part learning at once.
defaults:
  - override /algo: ppoc
  - override /env: snake_goal
  - override /stage: single
  - override /logger: csv
total_frames: 40_960
progress_bar: false
algo:
  n_options: 3
  hidden: [64, 64]
  epochs: 4
  minibatch_size: 256
env:
  num_envs: 8
  factory:
    max_steps: 500
collector:
  frames_per_batch: 2048
  reset_at_each_iter: false
checkpoint:
  every: 4
eval:
  every: 0
