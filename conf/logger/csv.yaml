backend: csv
experiment_name: optionrl
kwargs: {}
