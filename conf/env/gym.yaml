# Generic Gymnasium env: optionrl-train env=gym env.factory.env_name=CartPole-v1
# Any Box/Discrete/MultiDiscrete/MultiBinary env works as it is: a Discrete space comes as TorchRL's
# one-hot action and the policy writes one-hot codes (+env.factory.categorical_action_encoding=true
# gives integer actions instead; same law); float64 observations (MuJoCo) are cast to float32
# where the env is built (optionrl/apps/builders.py::build_env, TorchRL's DoubleToFloat).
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
# Running normalisation (optionrl/normalization.py). The statistics are env task state: saved in
# checkpoints, restored on resume and eval, frozen in (deterministic) evaluation.
# obs <- clip((obs - running mean) / sqrt(running var + eps), +-clip), every observation_keys entry
normalize_observations: false
observation_clip: 10.0 # null: no clipping
observation_epsilon: 1.0e-8
# reward <- clip(reward / sqrt(running var of R + eps), +-clip), R_t = r_t + reward_gamma R_{t-1}
# (restarted each episode); logged episode returns stay unscaled.
scale_rewards: false
reward_clip: 10.0 # null: no clipping
reward_epsilon: 1.0e-8
reward_gamma: ${algo.gamma}
