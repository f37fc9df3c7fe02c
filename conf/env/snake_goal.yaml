# Soft snake goal tracking (paper Sec. V): B natively batched MuJoCo snakes with a CPG actuator,
# task curriculum and Table II domain randomisation (envs/tasks/snake_goal.py).
# Swap the tables with e.g. `curriculum@env.factory.curriculum=paper` or
# `domain_randomization@env.factory.domain_randomization=off`, and the snake model with
# `snake@env.factory.snake=lagged` (conf/snake: paper_kf, the default, or lagged, the first one).
defaults:
  - /curriculum@factory.curriculum: quick
  - /domain_randomization@factory.domain_randomization: table_ii
  - /snake@factory.snake: paper_kf
  - _self_
factory:
  _target_: optionrl_envs.tasks.snake_goal.make_snake_goal_env
  task: # GoalTrackingConfig: reward weights c_v, c_g and failure rules (paper Sec. V-B, VI)
    reward_velocity: 1.0
    reward_goal: 1.0
    # signed: c_v v_g (moving away costs); absolute: c_v |v_g|, the paper's equation as printed,
    # under which the policy learned to run fast in any direction (docs/snake_results.md).
    velocity_term: signed
    starve_speed: 0.002 # m/s (COM speed over a control step)
    starve_time: 0.06 # s (paper: 60 ms)
    miss_steps: 30 # control steps with v_g < 0 (paper: 30)
    max_task_time: 60.0 # s
  # snake: SnakeConfig overrides from conf/snake (add more, e.g. +env.factory.snake.n_links=6)
  max_steps: 1000 # control steps per physical episode (50 s at 20 Hz)
  seed: null # the app seeds the env (env.set_seed)
  action_bound: 3.0 # CPG action a in [-3, 3]: tonic inputs sigmoid(a) in [0.05, 0.95]
  fixed_kf: null # a number fixes K_f and removes the kf action (flat PPO)
  # true: K_f becomes a fifth continuous action (in [-action_bound, action_bound] mapped onto
  # [kf_min, kf_max]) for a flat policy that sets the frequency itself (experiment=snake_ppo_kf)
  kf_action: false
  # Rhythm filter of the tonic action a (envs/snake/action_filter.py; same for PPOC and PPO),
  # null = off. Recommended (envs/snake/README.md): a first-order low-pass,
  # 'env.factory.tonic_filter={mode:lowpass,cutoff_hz:0.1}'; or hold a for a fraction of the CPG
  # period at the current K_f, {mode: hold, hold_fraction: 1.0}.
  tonic_filter: null
  physics_threads: 1 # threads stepping the snakes in parallel (same results)
batching: native
num_envs: 4
batch_arg: num_envs # the factory's batch-size argument; the builder passes num_envs to it
observation_keys: [observation] # [goal_state (4), curvature (n), prev_action (n)]
action_key: action
# K_f of each option, written to the env's "kf" action; must contain 1.0 (stage 1 of the paper).
option_features: [0.5, 0.75, 1.0]
option_feature_key: kf
transforms: []
