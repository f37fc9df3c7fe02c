# @package _global_
# PPOC on Pendulum-v1 (examples/pendulum.py compares it with experiment=pendulum_ppo).
defaults:
  - override /algo: ppoc
  - override /env: pendulum
  - override /stage: single
total_frames: 200_000
algo:
  n_options: 2
  hidden: [128, 128] # pinned: on this preset, algo=oc or ioc_oc would take oc.yaml's [64, 64]
  lr: 1.0e-3
  critic_lr: 1.0e-3
  gamma: 0.95
  lmbda: 0.95
  epochs: 10
  minibatch_size: 256
env:
  num_envs: 8
collector:
  frames_per_batch: 2048
checkpoint:
  every: 20
eval:
  every: 10
  episodes: 8
  max_steps: 200
