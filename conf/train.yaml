# Primary config of `optionrl-train`. Groups: algo, env, stage, logger, experiment (presets).
defaults:
  - _self_
  - algo: ppoc
  - env: pendulum
  - stage: single
  - logger: csv
  - experiment: null

seed: 0
device: cpu
# torch intra-op threads: 1 is fastest for small MLPs (measured: a tiny run took 7.1 s with the
# default threads on a loaded 2-core machine, 0.9 s with 1); raise it for big networks.
torch_threads: 1
total_frames: 100_000
# Stop after this many training iterations (null = run to total_frames); a checkpoint is written.
max_iterations: null
# Stop after this many minutes of wall clock in this invocation (null = no limit); a checkpoint is
# written and `resume=` continues. `wall_time_min` logs the total over resumed invocations.
max_minutes: null
# Stop once this logged metric reaches 1 (e.g. task_passed_final: the curriculum's top level).
stop_when: null
# Output directory (Hydra's run/sweep dir by default).
run_dir: ${hydra:runtime.output_dir}
# Path of a checkpoint to resume from (e.g. ${run_dir}/checkpoints/last.pt of a killed run).
resume: null
progress_bar: true

collector:
  frames_per_batch: 2048
  # Reset every env at the start of each batch (makes resumed runs bit-identical; off for
  # long-horizon tasks whose episodes span batches).
  reset_at_each_iter: false

checkpoint:
  every: 10 # iterations; the last one is always written
  keep_every: null # also keep iteration-numbered copies every N iterations

eval:
  every: 10 # iterations; 0 disables periodic evaluation
  episodes: 4 # episodes per evaluation (at least; a batched env finishes several at once)
  max_steps: 1000 # steps per eval rollout
