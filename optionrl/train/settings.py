"""The training loop's settings (:class:`TrainSettings`, with the learner's
:class:`OptimizerSettings`) and the compile switch they carry."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, fields
from typing import Any

import torch
from torchrl.envs import EnvBase

from optionrl.train.collectors import BACKENDS, WORKER_BACKENDS

#: The optimisers ``algo.optimizer.name`` selects, and the hyperparameters (besides each param
#: group's own ``lr``) each one takes from :class:`OptimizerSettings`.
OPTIMIZERS: dict[str, tuple[type[torch.optim.Optimizer], tuple[str, ...]]] = {
    "adam": (torch.optim.Adam, ("betas", "eps", "weight_decay")),
    "adamw": (torch.optim.AdamW, ("betas", "eps", "weight_decay")),
    "sgd": (torch.optim.SGD, ("momentum", "weight_decay")),
}


@dataclass(frozen=True)
class OptimizerSettings:
    """The learner's optimiser (``algo.optimizer``): a torch optimiser over the algorithm's
    param groups, each group at its own learning rate (``lr``, ``critic_lr``,
    ``termination_lr``: :func:`~optionrl.apps.algorithms.option_param_groups`).

    A hyperparameter left at None is the named optimiser's torch default (Adam and AdamW:
    ``betas=(0.9, 0.999)``, ``eps=1e-8``; ``weight_decay`` 0 for Adam and SGD, 0.01 for
    AdamW; SGD's ``momentum`` 0), so the default, ``adam`` with none set, is the optimiser
    every run had before the choice existed. Setting one the optimiser does not take
    (``betas`` for ``sgd``) is refused, not ignored.
    """

    name: str = "adam"
    betas: tuple[float, float] | None = None
    eps: float | None = None
    weight_decay: float | None = None
    momentum: float | None = None

    def __post_init__(self) -> None:
        if self.betas is not None:  # (a config's list)
            object.__setattr__(self, "betas", tuple(self.betas))
        if self.name not in OPTIMIZERS:
            raise ValueError(
                f"algo.optimizer.name must be one of {tuple(OPTIMIZERS)}, got {self.name!r}"
            )
        takes = OPTIMIZERS[self.name][1]
        for key, value in self.hyperparameters().items():
            if key not in takes:
                raise ValueError(
                    f"algo.optimizer.{key}={value!r} is not a hyperparameter of "
                    f"algo.optimizer.name={self.name} (it takes {', '.join(takes)}); drop it "
                    "or choose an optimiser that takes it"
                )

    def hyperparameters(self) -> dict[str, Any]:
        """The hyperparameters that are set (not None), as the torch optimiser takes them."""
        values = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "name"}
        return {k: v for k, v in values.items() if v is not None}

    def build(self, param_groups: Iterable[dict[str, Any]]) -> torch.optim.Optimizer:
        """The optimiser over ``param_groups``, with ``foreach=True``: one multi-tensor kernel
        per step, the same numbers as the per-tensor loop."""
        optimizer_class = OPTIMIZERS[self.name][0]
        return optimizer_class(param_groups, **self.hyperparameters(), foreach=True)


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
    #: The learner's optimiser (default: Adam at torch's defaults).
    optimizer: OptimizerSettings = field(default_factory=OptimizerSettings)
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
