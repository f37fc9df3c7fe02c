# @package _global_
# PPO on a Gymnasium MuJoCo locomotion task (default Hopper-v5; any other with
# env.factory.env_name=HalfCheetah-v5, Walker2d-v5, Ant-v5, ...), with the usual PPO-on-MuJoCo
# settings. Sources of the numbers:
#   [PPO]     Schulman et al. 2017, "Proximal Policy Optimization Algorithms", Sec. 6.1 and
#             Table 3 (MuJoCo hyperparameters);
#   [cleanrl] cleanrl/ppo_continuous_action.py, its Args defaults and make_env wrappers
#             (github.com/vwxyzjn/cleanrl).
# experiment=mujoco_ppoc is this file plus the option machinery: a PPO-vs-PPOC comparison
# differs in nothing else (tests/test_gym_envs.py checks). Deviations from cleanrl that
# optionrl does not offer: no learning-rate annealing (cleanrl anneals lr linearly to 0), no
# value-loss clipping (cleanrl clip_vloss=True; PPOCLoss has none), a tanh-squashed Gaussian with
# a state-dependent scale (cleanrl: Gaussian with a state-independent log-std, actions clipped).
defaults:
  - override /algo: ppo
  - override /env: gym
  - override /stage: single
total_frames: 1_000_000 # [PPO] Sec. 6.1: one million timesteps; [cleanrl] total_timesteps
algo:
  hidden: [64, 64] # [PPO] Sec. 6.1: two hidden layers of 64 units, tanh; [cleanrl] Agent
  lr: 3.0e-4 # [PPO] Table 3: Adam stepsize 3e-4; [cleanrl] learning_rate
  critic_lr: 3.0e-4 # [cleanrl] one Adam optimiser, one learning rate for actor and critic
  gamma: 0.99 # [PPO] Table 3: discount; [cleanrl] gamma
  lmbda: 0.95 # [PPO] Table 3: GAE parameter; [cleanrl] gae_lambda
  epochs: 10 # [PPO] Table 3: num. epochs; [cleanrl] update_epochs
  minibatch_size: 64 # [PPO] Table 3: minibatch size; [cleanrl] 2048 steps / num_minibatches 32
  max_grad_norm: 0.5 # [cleanrl] max_grad_norm (not given in [PPO])
  loss:
    clip_epsilon: 0.2 # [PPO] Sec. 6.1 / Table 1: epsilon = 0.2 did best; [cleanrl] clip_coef
    entropy_coeff: 0.0 # [PPO] Sec. 6.1: "we don't use an entropy bonus"; [cleanrl] ent_coef
    normalize_advantage: true # [cleanrl] norm_adv (per minibatch)
    # [cleanrl] value loss vf_coef 0.5 * 0.5 * mean((V - G)^2) = 0.25 * MSE ([PPO] Sec. 6.1:
    # separate policy and value networks, so c1 does not matter there)
    loss_critic_type: l2
    critic_coeff: 0.25
env:
  factory:
    env_name: Hopper-v5
  # one unbatched env, as [PPO] / [cleanrl] (num_envs 1: one env, 2048 steps per update);
  # without SerialEnv's layer a step costs less: 380-386 against 326-361 frames/s on
  # HalfCheetah-v5 (interleaved, 2026-12-15). collector.backend=multi|ray need batching=serial
  # and env.num_envs >= workers.
  batching: single
  num_envs: 1
  normalize_observations: true # [cleanrl] gym.wrappers.NormalizeObservation (epsilon 1e-8)
  observation_clip: 10.0 # [cleanrl] TransformObservation clip to [-10, 10]
  observation_epsilon: 1.0e-8 # Gymnasium NormalizeObservation default epsilon
  scale_rewards: true # [cleanrl] gym.wrappers.NormalizeReward(gamma=args.gamma)
  reward_clip: 10.0 # [cleanrl] TransformReward clip to [-10, 10]
  reward_epsilon: 1.0e-8 # Gymnasium NormalizeReward default epsilon
  reward_gamma: ${algo.gamma} # [cleanrl] NormalizeReward(gamma=args.gamma)
collector:
  frames_per_batch: 2048 # [PPO] Table 3: horizon T = 2048; [cleanrl] num_steps 2048 x 1 env
  reset_at_each_iter: false # [cleanrl] episodes continue across updates
checkpoint:
  every: 10
eval:
  # optionrl's deterministic evaluation (not in [PPO]/[cleanrl], which report training
  # episodes; episode_return is logged here too): every 10 batches (20,480 frames), 4 episodes
  # of at most 1000 steps (the v5 locomotion time limit)
  every: 10
  episodes: 4
  max_steps: 1000
