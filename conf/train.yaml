# Primary config of `optionrl-train`. Groups: algo, env, stage, logger, experiment (presets).
defaults:
  - train_schema # optionrl/apps/schema.py: the types of every key below
  - _self_
  - algo: ppoc
  - env: pendulum
  - stage: single
  - logger: csv
  - experiment: null

seed: 0
# torch intra-op threads: 1 is fastest for small MLPs (measured: a tiny run took 7.1 s with the
# default threads on a loaded 2-core machine, 0.9 s with 1); raise it for big networks.
torch_threads: 1
# torch.compile the learner's minibatch step and (collector.backend=single) the acting policy:
# 1.5-2.5x faster MuJoCo-preset updates and policy calls, after 15-60 s of compilation per
# process; the same run up to floating-point rounding (docs/training.md, "Compiling").
compile: false
total_frames: 100_000
# Stop after this many training iterations (null = run to total_frames); a checkpoint is written.
max_iterations: null
# Stop after this many minutes of wall clock in this invocation (null = no limit); a checkpoint is
# written and `resume=` continues. `wall_time_min` logs the total over resumed invocations.
max_minutes: null
# Stop once this logged metric reaches 1 (e.g. task_passed_final: the curriculum's top level).
stop_when: null
# Output directory: checkpoints, logs, last_metrics.json and Hydra's .hydra/ and train.log. In a
# sweep (-m) each job writes to run_dir/<what the sweep varies>, e.g. runs/study/seed=1.
run_dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
# Resume from a checkpoint (a path), `auto` (${run_dir}/checkpoints/last.pt if it exists, else
# start fresh), or null. The saved config is restored; only the settings listed in
# optionrl/apps/resume.py (RESUME_MAY_CHANGE) may differ (docs/training.md).
resume: null
# Start a fresh run from another run's learned weights, e.g. after a change of task (transfer):
# the model and (unless fresh_task_state) what the env takes of `checkpoint`'s task state
# (running normalisation statistics, curriculum level); a fresh optimiser, counters and RNG,
# the first stage. Same algo, network and env shapes as the source. A resume of this run continues from
# its own checkpoint (docs/training.md, "Starting from another run").
init:
  checkpoint: null
  fresh_task_state: false
# A config read from a file (resume=: the checkpoint's config and saved overrides) is built
# only if each callable it names (`_target_`) is one optionrl's own configs use or one this
# command line names (optionrl/apps/trust.py); add your own with trusted_targets=[pkg.make_env],
# or trust_checkpoint=true for a file you made yourself (docs/training.md, "What optionrl
# trusts"). Settings of this invocation: a resume never takes them from the file.
trusted_targets: []
trust_checkpoint: false
progress_bar: true

collector:
  frames_per_batch: 2048
  # Reset every env at the start of each batch (makes resumed runs bit-identical; off for
  # long-horizon tasks whose episodes span batches).
  reset_at_each_iter: false
  # single: collect in this process. multi: `workers` processes (TorchRL MultiSyncCollector),
  # each stepping env.num_envs / workers envs with a copy of the policy, seeded from `seed`;
  # the learner stays here. Each worker has its own task state (e.g. its own curriculum).
  # ray: the same workers as Ray actors (TorchRL RayCollector), here or on a cluster; same
  # batches as multi for the same workers (docs/scaling.md). Needs the `distributed` extra.
  backend: single
  workers: 2 # used by backend=multi|ray; must divide env.num_envs
  # backend=ray: null starts a local Ray instance for the run; `auto` attaches to the cluster
  # of `ray start --head` on this machine (or $RAY_ADDRESS); host:port or ray://host:port.
  ray_address: null
  # backend=multi|ray: the workers collect the next batch while the learner learns this one, with
  # the weights from before this update (a one-update policy lag; optionrl/train/overlap.py).
  # Stage switches take effect one batch later; resume stays exact.
  overlap: false

checkpoint:
  every: 10 # iterations; the last one is always written
  keep_every: null # also keep iteration-numbered copies every N iterations

eval:
  every: 10 # iterations; 0 disables periodic evaluation
  episodes: 4 # episodes per evaluation: the first 4 to end (a batched env ends several at once)
  max_steps: 1000 # steps per eval rollout

hydra:
  # run_dir's checks and lock before Hydra writes into it (optionrl/apps/run_dir.py)
  callbacks:
    run_dir:
      _target_: optionrl.apps.run_dir.RunDirCallback
  run:
    dir: ${run_dir}
  sweep:
    dir: ${run_dir}
    # a job's folder: the overrides the sweep varies, keys shortened, e.g. n_options=2,seed=1
    # (optionrl/apps/sweep.py); the same name each time the same sweep is issued
    subdir: ${optionrl_sweep_subdir:${hydra.overrides.task},${hydra.job.config.override_dirname.exclude_keys}}
  job:
    config:
      override_dirname:
        # the keys a resume may change (and init.checkpoint) stay out of the job's directory
        # name, so re-issuing a sweep with resume=auto finds each job's checkpoint: one list,
        # derived from RESUME_MAY_CHANGE (optionrl/apps/resume.py, sweep_dirname_excluded); at
        # the start of a sweep, the keys it holds fixed join it (optionrl/apps/sweep.py)
        exclude_keys: ${optionrl_sweep_dirname_excluded:}
