# PPOC: PPO option-critic (Klissarov et al. 2017; paper Sec. VI).
name: ppoc
n_options: null # null: one per env.option_features, else 4 (optionrl/apps/options.py)
hidden: [128, 128]
parameterisation: shared # shared | per_option_heads
distribution: tanh_normal # continuous actions: tanh_normal | normal
option_policy: softmax
lr: 3.0e-4
critic_lr: 5.0e-4 # paper: critic step size 5e-4
gamma: 0.99
lmbda: 0.95
epochs: 10
minibatch_size: 256
max_grad_norm: 0.5
loss:
  _target_: optionrl.objectives.PPOCLoss
  _partial_: true
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  option_entropy_coeff: 0.01
  option_policy_steps: switch # switch | all: steps that train pi_Omega
  termination_margin: 0.01
