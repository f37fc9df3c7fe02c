# Needs `pip install wandb` and a login (or WANDB_MODE=offline).
backend: wandb
experiment_name: optionrl
kwargs:
  wandb_kwargs:
    project: optionrl
