"""What runs in each collector worker of ``collector.backend=multi`` and ``ray``: its env
factory and seeds, its stop signals, and :class:`WorkerCollector`, the collector it runs with
the calls the trainer makes there (:mod:`optionrl.train.collectors`'s ``WorkerHooks``).

Worker ``i`` steps ``env.num_envs / workers`` envs (:func:`split_envs`) seeded, with its global
torch / numpy / ``random`` generators, by :func:`worker_seeds` of the run seed. Workers start
with SIGINT and SIGTERM blocked (:func:`stop_signals_blocked`) and ignore them from their first
instruction (:func:`ignore_stop_signals`): a Ctrl-C reaches only the main process's graceful
stop. A fault that ends a worker (a non-finite observation) is written to its fault report.
"""

from __future__ import annotations

import random
import signal
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from multiprocessing import resource_tracker
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import EnvBase

from optionrl.modules.behaviour import StageBehaviour
from optionrl.modules.executor import OptionExecutor
from optionrl.train.checkpoint import rng_state, set_rng_state
from optionrl.train.env_checks import NonFiniteObservation
from optionrl.train.signals import STOP_SIGNALS
from optionrl.train.task_hooks import collect_task_state, hook_metrics, restore_task_state

#: In a worker process: the file where it reports the fault that ends it (set by WorkerEnv).
_WORKER_FAULT_REPORT: dict[str, Path] = {}


def worker_seeds(seed: int, workers: int) -> list[int]:
    """Seed of each worker's env and global generators: numpy's ``SeedSequence(seed)`` spawns
    one independent child per worker (so worker streams never overlap, as ``seed + i`` would
    with the consecutive seeds of a ``SerialEnv``'s sub-envs)."""
    return [
        int(child.generate_state(1, np.uint32)[0])
        for child in np.random.SeedSequence(seed).spawn(workers)
    ]


def seed_globals(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - third-party code draws from the global generator
    torch.manual_seed(seed)


def ignore_stop_signals() -> None:
    """In a worker: ignore SIGINT/SIGTERM (the main process stops the run) and unblock them
    (they arrive blocked, see :func:`stop_signals_blocked`)."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


@contextmanager
def stop_signals_blocked() -> Iterator[None]:
    """Block SIGINT/SIGTERM in the calling thread while workers are started: the workers
    inherit the blocked mask, so a signal to the process group cannot kill one before it has
    installed :func:`ignore_stop_signals`; the main process receives its own copy when the
    block ends (a blocked signal stays pending, it is not lost)."""
    # multiprocessing's resource tracker unblocks SIGINT/SIGTERM after starting itself (CPython
    # 3.11), which the collector's first queue would do inside the block: start it before
    resource_tracker.ensure_running()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class WorkerEnv:
    """Picklable env factory of one worker: seeds the worker's global generators with ``seed``,
    then builds ``make_env(num_envs, seed)`` (the env is seeded by ``make_env``)."""

    def __init__(
        self,
        make_env: Callable[[int, int], EnvBase],
        num_envs: int,
        seed: int,
        fault_report: Path | None = None,
    ) -> None:
        self.make_env, self.num_envs, self.seed = make_env, num_envs, seed
        #: Where the worker writes the message of a fault that ends it (:class:`WorkerCollector`).
        self.fault_report = fault_report

    def __call__(self) -> EnvBase:
        if self.fault_report is not None:
            _WORKER_FAULT_REPORT["path"] = self.fault_report
        seed_globals(self.seed)
        return self.make_env(self.num_envs, self.seed)


def stage_behaviours(policy: nn.Module) -> dict[str, dict[str, Any]]:
    """``{module path: stage_behaviour.to_dict()}`` of every module of ``policy`` that acts
    under a stage's overrides (each :class:`~optionrl.modules.OptionExecutor`): the policy state
    that weights do not carry, as plain data."""
    return {
        path: sub.stage_behaviour.to_dict()
        for path, sub in policy.named_modules()
        if isinstance(sub, OptionExecutor)
    }


class WorkerCollector(Collector):
    """TorchRL's ``Collector``, run in each worker, plus the calls the trainer makes there.

    A non-finite observation ends the worker with exit code 1 and its message written to the
    worker's fault report (when it has one: :class:`WorkerEnv`), not with a traceback.
    """

    def iterator(self) -> Iterator[TensorDictBase]:
        try:
            yield from super().iterator()
        except NonFiniteObservation as err:
            report = _WORKER_FAULT_REPORT.get("path")
            if report is None:
                raise
            report.write_text(str(err))
            raise SystemExit(1) from None

    def worker_state(self) -> dict[str, Any]:
        return {"task_state": collect_task_state(self.env), "rng": rng_state()}

    def load_worker_state(self, state: Mapping[str, Any]) -> None:
        """Restore a worker's task and RNG states; a warm start (``state["warm_start"]``) hands
        over another run's task state only (``task_hooks.restore_task_state``)."""
        warm_start = bool(state.get("warm_start"))
        restore_task_state(self.env, state["task_state"], warm_start=warm_start)
        if not warm_start:
            set_rng_state(state["rng"])

    def hook_metrics(self) -> dict[str, list[float]]:
        return hook_metrics(self.env)

    def set_stage_behaviours(self, behaviours: Mapping[str, Mapping[str, Any]]) -> None:
        """Put the policy's executors in the stage :func:`stage_behaviours` describes."""
        modules = dict(self.policy.named_modules())
        missing = sorted(set(behaviours) - set(modules))
        if missing:
            raise RuntimeError(
                f"the worker's policy has no modules {missing} of the main process's policy"
            )
        for path, data in behaviours.items():
            modules[path].stage_behaviour = StageBehaviour.from_dict(data)


def split_envs(num_envs: int, workers: int, frames_per_batch: int, backend: str = "multi") -> int:
    """Envs per worker; ``ValueError`` naming the key when the split is not exact."""
    if workers < 1:
        raise ValueError(f"collector.workers must be >= 1, got {workers}")
    if num_envs % workers:
        raise ValueError(
            f"collector.workers={workers} must divide the env's batch of {num_envs} envs "
            "(env.num_envs): each worker steps an equal share"
        )
    if frames_per_batch % num_envs:
        raise ValueError(
            f"collector.frames_per_batch={frames_per_batch} must be a multiple of the "
            f"{num_envs} envs with collector.backend={backend} (each worker collects "
            "frames_per_batch / workers frames of whole steps)"
        )
    return num_envs // workers


def worker_env_factories(
    env: EnvBase,
    make_env: Callable[[int, int], EnvBase] | None,
    *,
    backend: str,
    workers: int,
    seed: int,
    frames_per_batch: int,
    fault_dir: Path | None = None,
) -> list[WorkerEnv]:
    """One :class:`WorkerEnv` per worker of ``collector.backend=backend``: worker ``i`` steps
    ``make_env(env.num_envs / workers, worker_seeds(seed, workers)[i])`` and reports a fault to
    ``fault_dir/worker_<i>.txt`` (with a ``fault_dir``); ``ValueError`` naming the key when
    ``env`` (the main process's env of the full batch) cannot be split so."""
    if make_env is None:
        raise ValueError(
            f"collector.backend={backend} needs a factory of worker envs "
            "(TrainSettings.worker_env; build_experiment sets it)"
        )
    if len(env.batch_size) != 1:
        raise ValueError(
            f"collector.backend={backend} needs a batched env with one batch dimension, got batch "
            f"size {tuple(env.batch_size)}; use env.batching=native|serial|parallel"
        )
    per_worker = split_envs(env.batch_size[0], workers, frames_per_batch, backend)
    return [
        WorkerEnv(
            make_env, per_worker, s, None if fault_dir is None else fault_dir / f"worker_{i}.txt"
        )
        for i, s in enumerate(worker_seeds(seed, workers))
    ]
