seed: 2
torch_threads: 1
compile: false
total_frames: 614400
max_iterations: null
max_minutes: 13.0
stop_when: null
run_dir: outputs/options_study/ppoc_until_xi0.5/seed=2
resume: auto
init:
  checkpoint: null
  fresh_task_state: false
progress_bar: false
collector:
  frames_per_batch: 4096
  reset_at_each_iter: false
  backend: single
  workers: 2
  ray_address: null
  overlap: false
checkpoint:
  every: 10
  keep_every: null
eval:
  every: 20
  episodes: 4
  max_steps: 1000
algo:
  name: ppoc
  hidden:
  - 128
  - 128
  distribution: tanh_normal
  lr: 0.0003
  critic_lr: 0.0005
  gamma: 0.99
  lmbda: 0.95
  epochs: 10
  minibatch_size: 256
  max_grad_norm: 0.5
  loss:
    clip_epsilon: 0.2
    entropy_coeff: 0.0
    normalize_advantage: true
    _target_: optionrl.objectives.PPOCLoss
    _partial_: true
    option_entropy_coeff: 0.01
    option_policy_steps: switch
    termination_margin: 0.5
  n_options: null
  parameterisation: shared
  option_policy: softmax
  epsilon: 0.05
  interest: false
logger:
  backend: csv
  experiment_name: optionrl
  kwargs: {}
env:
  factory:
    curriculum:
      window: 100
      levels:
      - goal_radius: 0.45
        fan_angle_deg: 20
        distance_low: 0.5
        distance_high: 0.9
        success_rate: 0.8
      - goal_radius: 0.4
        fan_angle_deg: 45
        distance_low: 0.6
        distance_high: 0.96
        success_rate: 0.8
      - goal_radius: 0.35
        fan_angle_deg: 70
        distance_low: 0.7
        distance_high: 1.02
        success_rate: 0.8
      - goal_radius: 0.3
        fan_angle_deg: 90
        distance_low: 0.8
        distance_high: 1.08
        success_rate: 0.8
      - goal_radius: 0.25
        fan_angle_deg: 120
        distance_low: 0.9
        distance_high: 1.14
        success_rate: 0.8
      - goal_radius: 0.21
        fan_angle_deg: 150
        distance_low: 1.0
        distance_high: 1.2
        success_rate: 0.8
      - goal_radius: 0.175
        fan_angle_deg: 180
        distance_low: 1.1
        distance_high: 1.26
        success_rate: 0.8
    domain_randomization:
      enabled: true
      ranges:
        ground_friction:
        - 0.1
        - 1.5
        wheel_friction:
        - 0.05
        - 0.1
        module_mass:
        - 0.035
        - 0.075
        tail_mass:
        - 0.065
        - 0.085
        head_mass:
        - 0.075
        - 0.125
        max_pressure:
        - 5.0
        - 12.0
        gravity_angle:
        - -0.001
        - 0.001
    snake:
      fill_rate: 3.5
    _target_: optionrl_envs.tasks.snake_goal.make_snake_goal_env
    task:
      reward_velocity: 1.0
      reward_goal: 1.0
      velocity_term: signed
      starve_speed: 0.002
      starve_time: 0.06
      miss_steps: 30
      max_task_time: 60.0
    max_steps: 1000
    seed: null
    action_bound: 3.0
    fixed_kf: null
    kf_action: false
    tonic_filter: null
    physics_threads: 1
  batching: native
  num_envs: 4
  batch_arg: num_envs
  observation_keys:
  - observation
  action_key: action
  option_features:
  - 0.45
  - 0.6
  - 0.75
  - 0.9
  - 1.0
  - 1.05
  option_feature_key: kf
  transforms: []
stage:
  stages:
  - name: fixed_option
    train:
    - intra_option_policy
    - critic
    fixed_option_feature: 1.0
    termination_enabled: false
    plateau:
    - metric: task_level
      patience: 20
      min_delta: 0.0
      window: 10
    - metric: episode_return
      patience: 20
      min_delta: 0.0
      window: 10
    until:
      task_passed_final: 1
  - name: options
