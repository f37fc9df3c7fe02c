# Needs `pip install tensorboard`.
backend: tensorboard
experiment_name: optionrl
kwargs: {}
