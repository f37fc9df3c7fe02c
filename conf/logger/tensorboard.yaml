# Needs the loggers extra (tensorboard); event files go under run_dir/logs.
backend: tensorboard
experiment_name: optionrl
kwargs: {}
