backend: none
experiment_name: optionrl
kwargs: {}
