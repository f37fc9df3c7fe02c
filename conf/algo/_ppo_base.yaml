# Settings shared by every PPO-style preset (algo=ppo, algo=ppoc): action distribution, optimiser,
# discounting, PPO epochs and minibatches, clipping, entropy and advantage normalisation (the
# network's widths are algo.hidden's default, DEFAULT_HIDDEN in optionrl/modules/networks.py, which
# oc.yaml narrows). ppo.yaml and ppoc.yaml extend this file and add only their loss class and, for
# PPOC, the option machinery, so a PPO-vs-PPOC comparison differs in nothing else. Not a preset of
# its own: select algo=ppo or algo=ppoc. (oc.yaml does not extend it: option-critic is an A2C-style
# method, one gradient step per batch with n-step returns and no clipping.)
# Both losses also agree on what is not set here: critic_coeff 1.0 and loss_critic_type
# smooth_l1 are the defaults of TorchRL's ClipPPOLoss and of optionrl's PPOCLoss. The loss values
# below are also the Python defaults of PPOCLoss, DACLoss, MOCLoss and InterestPPOCLoss (a script
# and a CLI run train the same algorithm: tests/test_defaults.py); they are set here because
# TorchRL's ClipPPOLoss (algo=ppo) defaults to entropy_coeff 0.01 and normalize_advantage false.
distribution: tanh_normal # continuous actions: tanh_normal | normal
lr: 3.0e-4
critic_lr: 5.0e-4 # paper (snake PPOC, Sec. VI): critic step size 5e-4
gamma: 0.99
lmbda: 0.95
epochs: 10
minibatch_size: 256
max_grad_norm: 0.5
loss:
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  # Standardise the advantage over each minibatch (the same rule in both losses:
  # optionrl.objectives.terms.standardize == TorchRL's PPO normalize_advantage).
  normalize_advantage: true
