# Generic two-stage schedule for envs without option features: option 0 and beta = 0 for a
# frame budget, then everything learns.
stages:
  - name: fixed_option
    train: [intra_option_policy, critic]
    fixed_option: 0
    termination_enabled: false
    max_frames: 50_000
  - name: options
