# Needs the loggers extra (mlflow-skinny); logs to a local file store under run_dir/logs
# (optionrl allows MLflow's file store, which MLflow 3 refuses unless MLFLOW_ALLOW_FILE_STORE).
backend: mlflow
experiment_name: optionrl
kwargs: {}
