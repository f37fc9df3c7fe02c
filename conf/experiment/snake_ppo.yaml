# @package _global_
# Flat PPO baseline for snake_ppoc: same networks, curriculum and DR, K_f fixed at 1.0 (the kf
# action is removed from the env and held constant), one stage.
defaults:
  - override /algo: ppo
  - override /env: snake_goal
  - override /curriculum@env.factory.curriculum: paper
  - override /domain_randomization@env.factory.domain_randomization: table_ii
  - override /stage: single
  - override /logger: csv
total_frames: 5_000_000
algo:
  hidden: [128, 128]
  critic_lr: 5.0e-4
env:
  num_envs: 4
  option_features: null
  option_feature_key: null
  factory:
    max_steps: 1000
    fixed_kf: 1.0
collector:
  frames_per_batch: 4096
  reset_at_each_iter: false
eval:
  every: 20
  episodes: 4
  max_steps: 1000
