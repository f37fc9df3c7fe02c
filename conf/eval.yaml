# Config of `optionrl-eval checkpoint=PATH`: the env/algo config is read from the checkpoint.
checkpoint: ???
seed: 12345
torch_threads: 1
episodes: 10
max_steps: 1000
# Where metrics.json is written (default: next to the checkpoint).
output: null
hydra:
  run:
    dir: .
  output_subdir: null
env_overrides: null
