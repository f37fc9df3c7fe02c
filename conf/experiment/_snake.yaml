# @package _global_
# What every snake method shares (snake_ppoc, snake_ppo, snake_dac, snake_moc, snake_ioc): the
# paper's setting (Sec. VI) of networks (128x128 MLPs), Adam with critic step size 5e-4,
# curriculum, Table II domain randomisation, 4 snakes in parallel (paper: 4 snakes, ~12 h),
# batch size and evaluation. The algorithm's own PPO settings come from algo/_ppo_base.yaml.
# Not a preset of its own: select one of the methods.
defaults:
  - override /env: snake_goal
  - override /curriculum@env.factory.curriculum: paper
  - override /domain_randomization@env.factory.domain_randomization: table_ii
  - override /logger: csv
total_frames: 5_000_000
algo:
  hidden: [128, 128] # pinned: on this preset, algo=oc or ioc_oc would take oc.yaml's [64, 64]
  critic_lr: 5.0e-4
env:
  num_envs: 4
  factory:
    max_steps: 1000
collector:
  frames_per_batch: 4096
  reset_at_each_iter: false
eval:
  every: 20
  episodes: 4
  max_steps: 1000
