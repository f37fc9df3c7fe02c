"""The overrides that make any env's run a seconds-long one (2 batches of 64 frames, a tiny
network, no evaluation, a checkpoint every batch): the CLI tests of the env matrix share them."""

TINY_OVERRIDES = [
    "collector.frames_per_batch=64",
    "env.num_envs=2",
    "algo.hidden=[16]",
    "algo.epochs=1",
    "algo.minibatch_size=64",
    "progress_bar=false",
    "eval.every=0",
    "checkpoint.every=1",
]
