# Classic on-policy option-critic (Bacon et al. 2017; A2OC-style, Harb et al. 2018):
# epsilon-greedy policy over options, one gradient step per batch.
defaults:
  - _option_schema # optionrl/apps/schema.py
  - _self_
name: oc
n_options: null # null: one per env.option_features, else 4 (optionrl/apps/options.py)
hidden: [64, 64]
parameterisation: per_option_heads
distribution: tanh_normal
option_policy: epsilon_greedy
epsilon: 0.05
lr: 7.0e-4
critic_lr: 7.0e-4
gamma: 0.99
lmbda: 1.0 # n-step returns to the rollout end (A2OC)
epochs: 1
minibatch_size: null # whole batch
max_grad_norm: 1.0
# the loss values are OptionCriticLoss's Python defaults too (tests/test_defaults.py)
loss:
  _target_: optionrl.objectives.OptionCriticLoss
  _partial_: true
  entropy_coeff: 0.01
  critic_coeff: 0.5
  termination_margin: 0.01
  state_value: policy # V(s) = sum_w pi_Omega(w|s) Q(s, w), Bacon et al. 2017's V_Omega
