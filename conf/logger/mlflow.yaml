# Needs `pip install mlflow`; logs to a file store under the run directory.
backend: mlflow
experiment_name: optionrl
kwargs: {}
