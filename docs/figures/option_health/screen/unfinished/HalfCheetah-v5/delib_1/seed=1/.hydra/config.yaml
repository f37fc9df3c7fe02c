seed: 1
torch_threads: 1
compile: true
total_frames: 300000
max_iterations: null
max_minutes: 26.9
stop_when: null
run_dir: outputs/option_health/screen/HalfCheetah-v5/delib_1/seed=1
resume: auto
init:
  checkpoint: null
  fresh_task_state: false
trusted_targets: []
trust_checkpoint: false
progress_bar: false
collector:
  frames_per_batch: 2048
  reset_at_each_iter: false
  backend: single
  workers: 2
  ray_address: null
  overlap: false
checkpoint:
  every: 10
  keep_every: null
eval:
  every: 10
  episodes: 4
  max_steps: 1000
algo:
  name: ppoc
  hidden:
  - 64
  - 64
  distribution: tanh_normal
  lr: 0.0003
  critic_lr: 0.0003
  gamma: 0.99
  lmbda: 0.95
  epochs: 10
  minibatch_size: 64
  max_grad_norm: 0.5
  optimizer:
    name: adam
    betas: null
    eps: null
    weight_decay: null
    momentum: null
  loss:
    clip_epsilon: 0.2
    entropy_coeff: 0.0
    normalize_advantage: true
    _target_: optionrl.objectives.PPOCLoss
    _partial_: true
    option_entropy_coeff: 0.01
    option_policy_steps: switch
    termination_margin: 0.01
    loss_critic_type: l2
    critic_coeff: 0.25
  coefficient_schedule: null
  n_options: 2
  parameterisation: shared
  option_policy: softmax
  epsilon: 0.05
  interest: false
  deliberation_cost: 1.0
  termination_lr: null
  diversity_bonus: null
logger:
  backend: csv
  experiment_name: optionrl
  kwargs: {}
env:
  factory:
    _target_: torchrl.envs.GymEnv
    env_name: HalfCheetah-v5
  batching: single
  num_envs: 1
  observation_keys:
  - observation
  action_key: action
  option_features: null
  option_feature_key: null
  transforms: []
  normalize_observations: true
  observation_clip: 10.0
  observation_epsilon: 1.0e-08
  scale_rewards: true
  reward_clip: 10.0
  reward_epsilon: 1.0e-08
  reward_gamma: ${algo.gamma}
stage:
  stages:
  - name: train
