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
  loss:
    # Deliberation cost xi of the termination loss beta (Q - V + xi) is a margin on Q - V, whose
    # scale here is ~ reward / (1 - gamma) ~ 50: with the default 0.01 the options switched on 96%
    # of the steps (snake_quick, 40,960 frames); 0.5 gives options lasting ~18 steps (5% switches).
    termination_margin: 0.5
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
