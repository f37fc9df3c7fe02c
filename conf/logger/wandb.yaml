# Needs the loggers extra and a login, or offline: +logger.kwargs.wandb_kwargs.offline=true
# (or WANDB_MODE=offline); the run files go under run_dir/logs/wandb.
backend: wandb
experiment_name: optionrl
kwargs:
  wandb_kwargs:
    project: optionrl
