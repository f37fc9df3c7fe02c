# @package _global_
# The README's main job: the paper's setting (experiment=snake_ppoc: PPOC with 128x128 MLPs, the
# paper curriculum from level 0, Table II domain randomisation, stage 1 with K_f fixed at 1.0),
# 8 snakes, cut to 81,920 frames (20 iterations, ~5 min on 2 cores). It climbs to level 2 of 7 with
# 0.19 reward per step at the end; uniformly random actions reach level 1 and 0.085 per step in
# 122,880 frames (python -m optionrl_envs.tasks.benchmark --baseline 122880 --curriculum paper
# --num-envs 8 --max-steps 1000).
defaults:
  - snake_ppoc
  - _self_
total_frames: 81_920
env:
  num_envs: 8
checkpoint:
  every: 4
eval:
  every: 0
