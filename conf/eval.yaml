# Config of `optionrl-eval checkpoint=PATH [scenario=NAME]`: the env/algo config is read from the
# checkpoint; a scenario (conf/scenario/: fixed_goals, moving_target, heldout_physics) adds env
# overrides and its own evaluator.
defaults:
  - _self_
  - scenario: null
  - override hydra/job_logging: stdout # log to the terminal, no eval.log in the working dir
checkpoint: ???
seed: 12345
torch_threads: 1
episodes: 10
# deterministic: the mode of every distribution (actions, option choice, termination);
# random: sample them, as the policy acted while it trained (without a scenario only)
exploration: deterministic
max_steps: 1000
# Where metrics.json is written (default: outputs/eval/<run>/<scenario>/metrics.json).
output: null
hydra:
  run:
    dir: .
  output_subdir: null
env_overrides: null
# The checkpoint's config is built only if each callable it names (`_target_`) is one optionrl's
# own configs use (optionrl/apps/trust.py). For a checkpoint of your own env, name its factory:
# trusted_targets=[mypkg.make_env]; trust_checkpoint=true builds a file you made yourself
# unchecked (docs/training.md, "What optionrl trusts").
trusted_targets: []
trust_checkpoint: false
# video=true also writes video.mp4 next to metrics.json: `video_steps` deterministic steps of the
# policy, from the env's render_frame() hook (the snake: first snake, goal marked; offscreen GL:
# MUJOCO_GL=egl or osmesa)
video: false
video_steps: 600
video_fps: 20
