# @package _global_
# The paper's setting (Sec. VI): PPOC with 128x128 MLPs, Adam with critic step size 5e-4,
# options = K_f values, stage 1 with K_f fixed at 1.0 and beta = 0 until the task level and the
# reward plateau, then everything learns (stage/paper), the paper's curriculum, Table II domain
# randomisation, 4 snakes in parallel (paper: 4 snakes, ~12 h).
defaults:
  - override /algo: ppoc
  - override /env: snake_goal
  - override /curriculum@env.factory.curriculum: paper
  - override /domain_randomization@env.factory.domain_randomization: table_ii
  - override /stage: paper
  - override /logger: csv
total_frames: 5_000_000
algo:
  loss:
    # Deliberation cost xi of the termination loss beta (Q - V + xi) is a margin on Q - V, whose
    # scale here is ~ reward / (1 - gamma) ~ 50: with the default 0.01 the options switched on 96%
    # of the steps (a 40,960-frame run with the |v_g| reward); 0.5 gave options lasting ~18 steps
    # there, and in stage 2 of the paper-setting run switching died out within 60k frames
    # (docs/snake_results.md).
    termination_margin: 0.5
  hidden: [128, 128]
  critic_lr: 5.0e-4
env:
  num_envs: 4
  option_features: [0.45, 0.6, 0.75, 0.9, 1.0, 1.05]
  factory:
    max_steps: 1000
collector:
  frames_per_batch: 4096
  reset_at_each_iter: false
eval:
  every: 20
  episodes: 4
  max_steps: 1000
