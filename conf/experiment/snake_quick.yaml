# @package _global_
# The README's main job: the paper's setting (experiment=snake_ppoc: PPOC with 128x128 MLPs, the
# paper curriculum from level 0, Table II domain randomisation, stage 1 with K_f fixed at 1.0) on
# the default snake (paper_kf), 8 snakes, cut to 163,840 frames (40 iterations). Measured
# 2026-12-15 (MuJoCo 4.0.1, torch 2.13 CPU, this project's AVX-512 machine), seeds 0-4:
# curriculum level 2 / 2 / 2 / 2 / 3 of 7 at the end, last physical episode 0.27 / 0.36 / 0.28 /
# 0.33 / 0.71 reward per step. Uniformly random actions over the same 163,840 frames stay at
# level 1 with 0.150 per step (python -m benchmarks.goal_env --baseline 163840 --curriculum
# paper --num-envs 8 --max-steps 1000). Seeds reproduce bit for bit on one machine, not across
# CPUs (python -m benchmarks.reproducibility; README "Reproducibility").
defaults:
  - snake_ppoc
  - _self_
total_frames: 163_840
env:
  num_envs: 8
  factory:
    # the 8 snakes' physics on both cores of a 2-core machine: the same numbers as on one
    # (tests/test_snake_envs.py), the learner stays on one torch thread
    physics_threads: 2
checkpoint:
  every: 4
eval:
  every: 0
