# @package _global_
# The README's main job: the paper's setting (experiment=snake_ppoc: PPOC with 128x128 MLPs, the
# paper curriculum from level 0, Table II domain randomisation, stage 1 with K_f fixed at 1.0),
# 8 snakes, cut to 81,920 frames (20 iterations, ~5 min on 2 cores). The paper-setting run climbed
# to level 2 of 7 in that many frames (docs/training.md); a random policy stays at level 0.
defaults:
  - snake_ppoc
  - _self_
total_frames: 81_920
progress_bar: false
env:
  num_envs: 8
checkpoint:
  every: 4
eval:
  every: 0
