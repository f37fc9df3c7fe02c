# @package _global_
# PPOC on a Gymnasium MuJoCo locomotion task: experiment=mujoco_ppo (every number and its source
# is there) with algo=ppoc and 2 options. Only the option machinery differs from mujoco_ppo
# (tests/test_gym_envs.py checks): n_options, the option parameterisation and policy over
# options, and PPOCLoss's option terms (option_entropy_coeff, option_policy_steps,
# termination_margin: algo/ppoc.yaml's values).
defaults:
  - mujoco_ppo
  - override /algo: ppoc
  - _self_
algo:
  n_options: 2
