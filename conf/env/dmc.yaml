# dm_control suite tasks through TorchRL's DMControlEnv(env_name, task_name):
#   optionrl-train env=dmc env.factory.env_name=cartpole env.factory.task_name=swingup
# (every flat-observation task of dm_control.suite.BENCHMARKING: walker/walk, cheetah/run, ...).
# The suite's float64 specs are cast to float32 where the env is built (build_env: DoubleToFloat,
# the helper optionrl.prepare_env uses too), and the task's observation dict ({position,
# velocity, ...}) is concatenated into one `observation` vector, entries sorted by name
# (CatTensors below, over env.observation_entries).
factory:
  _target_: torchrl.envs.DMControlEnv
  env_name: cartpole
  task_name: swingup
batching: serial
num_envs: 4
observation_keys: [observation]
action_key: action
option_features: null
option_feature_key: null
# The entries concatenated into `observation`: looked up in suite_observations below; a task
# outside the table fails with "Interpolation key 'env.suite_observations.<domain>.<task>' not
# found": name its entries, e.g. env.observation_entries=[position,velocity].
observation_entries: ${env.suite_observations.${env.factory.env_name}.${env.factory.task_name}}
transforms:
  - _target_: torchrl.envs.CatTensors
    in_keys: ${env.observation_entries}
    out_key: observation
# Running normalisation as in conf/env/gym.yaml (optionrl/normalization.py).
normalize_observations: false
observation_clip: 10.0 # null: no clipping
observation_epsilon: 1.0e-8
scale_rewards: false
reward_clip: 10.0 # null: no clipping
reward_epsilon: 1.0e-8
reward_gamma: ${algo.gamma}
# Observation entries of each task, sorted (tests/test_env_matrix.py checks them against
# dm_control.suite). manipulator/bring_ball is left out: its arm_pos is 2-D (8, 2), so it needs a
# FlattenObservation before CatTensors.
suite_observations:
  acrobot:
    swingup: [orientations, velocity]
    swingup_sparse: [orientations, velocity]
  ball_in_cup:
    catch: [position, velocity]
  cartpole:
    balance: [position, velocity]
    balance_sparse: [position, velocity]
    swingup: [position, velocity]
    swingup_sparse: [position, velocity]
  cheetah:
    run: [position, velocity]
  finger:
    spin: [position, touch, velocity]
    turn_easy: [dist_to_target, position, target_position, touch, velocity]
    turn_hard: [dist_to_target, position, target_position, touch, velocity]
  fish:
    upright: [joint_angles, upright, velocity]
    swim: [joint_angles, target, upright, velocity]
  hopper:
    stand: [position, touch, velocity]
    hop: [position, touch, velocity]
  humanoid:
    stand: [com_velocity, extremities, head_height, joint_angles, torso_vertical, velocity]
    walk: [com_velocity, extremities, head_height, joint_angles, torso_vertical, velocity]
    run: [com_velocity, extremities, head_height, joint_angles, torso_vertical, velocity]
  pendulum:
    swingup: [orientation, velocity]
  point_mass:
    easy: [position, velocity]
  reacher:
    easy: [position, to_target, velocity]
    hard: [position, to_target, velocity]
  swimmer:
    swimmer6: [body_velocities, joints, to_target]
    swimmer15: [body_velocities, joints, to_target]
  walker:
    stand: [height, orientations, velocity]
    walk: [height, orientations, velocity]
    run: [height, orientations, velocity]
