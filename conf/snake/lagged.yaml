# The first calibration (SnakeConfig's own defaults): chambers with a first-order pressure lag,
# on which speed is governed by the tonic amplitude rather than K_f (envs/snake/README.md). Runs
# and checkpoints made before the paper_kf default (env.factory.snake: {}) build this model.
# Select it with `snake@env.factory.snake=lagged`.
{}
