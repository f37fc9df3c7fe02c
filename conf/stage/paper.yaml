# Paper Sec. VI-A: stage 1 fixes the option at K_f = 1.0 with beta = 0 and trains the
# intra-option policy and the critic; when the task level and the reward stop improving,
# stage 2 lets every part learn (termination and policy over options unfreeze).
stages:
  - name: fixed_option
    train: [intra_option_policy, critic]
    fixed_option_feature: 1.0 # index of K_f = 1.0 in env.option_features
    termination_enabled: false
    plateau:
      - {metric: task_level, patience: 20, min_delta: 0.0, window: 10}
      - {metric: episode_return, patience: 20, min_delta: 0.0, window: 10}
  - name: options
