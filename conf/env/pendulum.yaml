# Any Gymnasium id through TorchRL's GymEnv: copy this file or override env.factory.env_name.
factory:
  _target_: torchrl.envs.GymEnv
  env_name: Pendulum-v1
batching: serial # native (the factory returns a batched env) | serial | parallel | single
num_envs: 4
observation_keys: [observation]
action_key: action
# Option feature table written to the env action (e.g. the snake's K_f per option): null = none.
option_features: null
option_feature_key: null
transforms: [] # extra TorchRL transforms, each a {_target_: ...} mapping
