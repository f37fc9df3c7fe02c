"""The training loop's settings (:class:`TrainSettings`) and the compile switch they carry."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from torchrl.envs import EnvBase

from optionrl.train.collectors import BACKENDS, WORKER_BACKENDS


@dataclass
class TrainSettings:
    """Loop settings (see ``conf/train.yaml``)."""

    total_frames: int
    frames_per_batch: int
    epochs: int
    minibatch_size: int | None
    max_grad_norm: float | None
    reset_at_each_iter: bool = False
    max_iterations: int | None = None
    max_minutes: float | None = None
    stop_when: str | None = None
    checkpoint_every: int = 10
    keep_every: int | None = None
    eval_every: int = 10
    eval_episodes: int = 4
    eval_max_steps: int = 1000
    eval_seed: int = 10_000
    progress_bar: bool = True
    #: torch's intra-op threads for learning, re-applied before every update (closing a TorchRL
    #: batched env at the end of collection raises the process's count); None leaves it alone.
    torch_threads: int | None = None
    #: ``single``: one collector in this process; ``multi``: ``collector_workers`` processes
    #: (:mod:`optionrl.train.collectors`), whose env seeds derive from ``seed``; ``ray``: the
    #: same workers as Ray actors (:mod:`optionrl.train.ray_collector`).
    collector_backend: str = "single"
    collector_workers: int = 1
    #: Collect the next batch while learning this one (``multi``, ``ray``): :mod:`~.overlap`.
    collector_overlap: bool = False
    #: ``ray``: the Ray instance to attach to (None: start a local one; ``"auto"``,
    #: ``"host:port"``): :func:`optionrl.train.ray_collector.ray_init_kwargs`.
    ray_address: str | None = None
    #: ``torch.compile`` the learner's minibatch step (the loss and its backward pass) and,
    #: with ``collector_backend="single"``, the acting policy (TorchRL's ``compile_policy``);
    #: see :func:`enable_compile`.
    compile: bool = False
    seed: int = 0
    #: ``(num_envs, seed) -> env`` building one worker's env (needed by ``multi`` and ``ray``;
    #: set by ``optionrl.apps.experiment.build_experiment``).
    worker_env: Callable[[int, int], EnvBase] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        for name in ("total_frames", "frames_per_batch", "epochs", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.collector_backend not in BACKENDS:
            raise ValueError(
                f"collector.backend must be one of {BACKENDS}, got {self.collector_backend!r}"
            )
        if self.collector_workers < 1:
            raise ValueError(f"collector.workers must be >= 1, got {self.collector_workers}")
        if self.collector_overlap and self.collector_backend not in WORKER_BACKENDS:
            raise ValueError(
                "collector.overlap=true needs collector.backend=multi or ray (collection on "
                f"worker processes), got collector.backend={self.collector_backend}; set "
                "collector.backend=multi or collector.overlap=false"
            )
        if self.max_minutes is not None and self.max_minutes <= 0:
            raise ValueError(f"max_minutes must be > 0 or null, got {self.max_minutes}")
        if self.minibatch_size is not None and self.minibatch_size < 1:
            raise ValueError(f"minibatch_size must be >= 1 or null, got {self.minibatch_size}")


def enable_compile() -> bool:
    """Prepare ``torch.compile`` for training (returns True, TorchRL's ``compile_policy`` flag).

    Sets inductor's ``fallback_random``: compiled sampling (actions, options, terminations)
    then draws from torch's own generator exactly as eager code does, so a compiled run takes
    the same random numbers as an eager one and its checkpointed RNG state resumes it; compiled
    and eager runs then differ by floating-point rounding only (fused kernels sum in another
    order), not bit for bit.
    """
    import torch._inductor.config as inductor  # (loads the compiler only when asked for)

    inductor.fallback_random = True
    return True
