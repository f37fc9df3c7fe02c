# Generic Gymnasium env: optionrl-train env=gym env.factory.env_name=CartPole-v1
factory:
  _target_: torchrl.envs.GymEnv
  env_name: ???
batching: serial
num_envs: 4
observation_keys: [observation]
action_key: action
option_features: null
option_feature_key: null
transforms: []
