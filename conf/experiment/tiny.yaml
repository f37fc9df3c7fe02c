# @package _global_
# A seconds-long smoke run (used by the tests): PPOC on Four Rooms, 2 iterations of 64 frames.
defaults:
  - override /algo: ppoc
  - override /env: four_rooms
  - override /logger: csv
total_frames: 128
progress_bar: false
algo:
  n_options: 2
  hidden: [16, 16]
  epochs: 2
  minibatch_size: 32
env:
  num_envs: 2
  factory:
    max_steps: 50
collector:
  frames_per_batch: 64
  reset_at_each_iter: true
checkpoint:
  every: 1
eval:
  every: 1
  episodes: 1
  max_steps: 20
