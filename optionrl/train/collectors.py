"""The trainer's collectors: ``collector.backend=single`` (one TorchRL ``Collector`` in the main
process, the default), ``multi`` (TorchRL's ``MultiSyncCollector``: ``collector.workers``
processes, each stepping its own share of the ``env.num_envs`` envs with a copy of the policy;
the learner stays in the main process) or ``ray`` (the same workers as Ray actors, possibly on
other machines: :mod:`optionrl.train.ray_collector`).

``multi`` is synchronous: the workers step while the main process waits, then the main process
learns while they wait, so every batch is collected by the weights just learned (on-policy, as
with ``single``) and the run is reproducible for a fixed worker count. Batches have the
single-process layout ``[env.num_envs, T]``: worker ``i``'s envs are rows ``i * n/workers`` to
``(i + 1) * n/workers - 1``.

What the trainer reaches in the workers goes through the collector's ``map_fn`` to
:class:`WorkerCollector` (the ``collector_class`` each worker runs), between batches, when the
workers are idle (:class:`WorkerHooks`, shared by ``multi`` and ``ray``):

- task state (:mod:`optionrl.train.task_hooks`) and RNG states, for checkpoints and resume;
- ``metrics()`` hook values, logged as their mean over all workers' hook owners (as for a
  ``SerialEnv``'s sub-envs);
- the stage's overrides of the acting policy, as data: each executor's ``stage_behaviour``
  (:class:`~optionrl.modules.behaviour.StageBehaviour`, its ``to_dict()``), sent before a batch
  whenever it changed (:func:`stage_behaviours`); weights go through TorchRL's
  ``SharedMemWeightSyncScheme(atomic=True)`` before every batch.

Each worker's env seed (and the seed of its global torch / numpy / ``random`` generators, which
its policy samples from) is :func:`worker_seeds` of the run seed. Workers ignore SIGINT and
SIGTERM from the moment they start (a Ctrl-C or ``kill`` of the process group reaches only the
main process's graceful stop, :mod:`optionrl.train.signals`), and exit when the main process
shuts them down or dies (their pipe to it closes).

A worker that dies (``kill -9``, the out-of-memory killer, a crash) ends the run with
:class:`CollectorWorkerDied`, naming its index, PID and exit code or signal: TorchRL's own
reports of it (a ``BrokenPipeError``, "At least one process failed", a failed ``close()`` of the
workers that ignore SIGTERM) are turned into that error, and the other workers are killed at
once, since their batch is of no use without the dead one's. A worker whose env returns a
non-finite observation (:mod:`optionrl.train.env_checks`) reports that message to the main
process before it exits, and the error carries it.
"""

from __future__ import annotations

import logging
import shutil
import signal
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.collectors import MultiSyncCollector
from torchrl.envs import EnvBase
from torchrl.weight_update import SharedMemWeightSyncScheme

from optionrl.train.collector_workers import (
    WorkerCollector,
    ignore_stop_signals,
    stage_behaviours,
    stop_signals_blocked,
    worker_env_factories,
)
from optionrl.train.task_hooks import merge_task_metrics

log = logging.getLogger(__name__)

BACKENDS = ("single", "multi", "ray")
#: The backends whose envs step in :class:`WorkerCollector` workers (:class:`WorkerHooks`).
WORKER_BACKENDS = ("multi", "ray")
#: Seconds an IPC error waits for the worker process behind it to be seen dead (a closed pipe
#: can be noticed before the process has been reaped).
WORKER_DEATH_PATIENCE_S = 2.0


class CollectorWorkerDied(RuntimeError):
    """A collector worker process ended while the run needed it."""

    def __init__(self, index: int, pid: int | None, exitcode: int, report: str | None = None):
        self.index, self.pid, self.exitcode = index, pid, exitcode
        if exitcode < 0:
            try:
                how = f"was killed by {signal.Signals(-exitcode).name}"
            except ValueError:
                how = f"was killed by signal {-exitcode}"
        else:
            how = f"exited with code {exitcode}"
        cause = (
            f". {report}"
            if report
            else "; if the system killed it (out of memory), lower env.num_envs or "
            "collector.workers."
        )
        super().__init__(
            f"Collector worker {index} (PID {pid}) {how} while the run used it "
            f"(collector.backend=multi); the other workers were stopped{cause}"
        )


class WorkerHooks:
    """The trainer's calls into the :class:`WorkerCollector` workers of a multi-worker collector
    (mixed in before TorchRL's collector class, whose ``map_fn`` reaches the workers): the
    policy's stage behaviour pushed as data after a weight update when it changed, and the
    workers' task state, RNG states and metrics on request (between batches)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._main_policy = kwargs["policy"]
        self._behaviours = stage_behaviours(self._main_policy)  # as the workers receive it
        self._final_state: list[dict[str, Any]] | None = None
        super().__init__(*args, **kwargs)

    @property
    def workers_closed(self) -> bool:
        """Whether the workers were shut down (or are not started yet)."""
        raise NotImplementedError

    def update_policy_weights_(self, *args: Any, **kwargs: Any) -> None:
        super().update_policy_weights_(*args, **kwargs)
        if self.workers_closed:
            return
        current = stage_behaviours(self._main_policy)
        if current != self._behaviours:
            self.map_fn("set_stage_behaviours", [(current,)] * self.num_workers)
            self._behaviours = current

    def worker_states(self) -> list[dict[str, Any]]:
        """Each worker's task state and RNG states (after shutdown: those at shutdown)."""
        if self._final_state is not None:
            return self._final_state
        if self.workers_closed:
            raise RuntimeError("the collector workers were shut down before their state was read")
        return self.map_fn("worker_state")

    def load_worker_states(self, states: list[dict[str, Any]]) -> None:
        """Restore each worker's task state and RNG states (``states[i]`` into worker ``i``)."""
        self.map_fn("load_worker_state", [(state,) for state in states])

    def task_metrics(self, batch: TensorDictBase) -> dict[str, float]:
        """What ``task_hooks.task_metrics`` logs for one env, over all workers: each hook's mean
        over every worker's hook owners, and the batch mean of each ``task_*`` entry."""
        values: dict[str, list[float]] = {}
        for worker in self.map_fn("hook_metrics"):
            for name, v in worker.items():
                values.setdefault(name, []).extend(v)
        return merge_task_metrics(values, batch)

    def shutdown(self, *args: Any, read_state: bool = True, **kwargs: Any) -> None:
        """Read the workers' state one last time (for the final checkpoint; not without
        ``read_state``), then stop them."""
        if read_state and self._final_state is None and not self.workers_closed:
            try:
                self._final_state = self.map_fn("worker_state")
            except Exception as err:  # a dead worker: shut the others down all the same
                log.warning("could not read the collector workers' state: %s", err)
        super().shutdown(*args, **kwargs)


class MultiProcessCollector(WorkerHooks, MultiSyncCollector):
    """``MultiSyncCollector`` of :class:`WorkerCollector` workers for the trainer: batches in the
    single-process layout, weights (and a changed stage behaviour) pushed before every batch, and
    the workers' task state, RNG states and metrics on request (:class:`WorkerHooks`).

    A worker that dies raises :class:`CollectorWorkerDied` from the batch loop and every call
    into the workers; ``fault_dir`` holds the workers' fault reports (:class:`WorkerEnv`) and is
    removed at shutdown. Build it with :func:`make_multi_collector`.
    """

    def __init__(self, *args: Any, fault_dir: Path, **kwargs: Any) -> None:
        self._fault_dir = fault_dir
        super().__init__(*args, **kwargs)

    @property
    def workers_closed(self) -> bool:
        return self.closed

    def dead_worker(self) -> CollectorWorkerDied | None:
        """The first worker process that has ended, as the error to raise (None: all alive)."""
        for index, proc in enumerate(getattr(self, "procs", ())):
            try:
                exitcode = proc.exitcode
            except ValueError:  # closed by TorchRL after it found a dead worker
                continue
            if exitcode is not None:
                report = self._fault_dir / f"worker_{index}.txt"
                text = report.read_text() if report.is_file() else None
                return CollectorWorkerDied(index, proc.pid, exitcode, text)
        return None

    @contextmanager
    def _watching_workers(self) -> Iterator[None]:
        """Raise :class:`CollectorWorkerDied` (from the original error) for an error of the
        block that a dead worker caused."""
        try:
            yield
        except Exception as err:
            deadline = time.monotonic() + WORKER_DEATH_PATIENCE_S
            while (died := self.dead_worker()) is None and time.monotonic() < deadline:
                time.sleep(0.02)
            if died is None:
                raise
            raise died from err

    def iterator(self) -> Iterator[TensorDictBase]:
        batches = super().iterator()
        try:
            while True:
                with self._watching_workers():
                    batch = next(batches, None)
                if batch is None:
                    return
                yield batch
        finally:
            batches.close()

    def map_fn(self, *args: Any, **kwargs: Any) -> list[Any]:
        with self._watching_workers():
            return super().map_fn(*args, **kwargs)

    def update_policy_weights_(self, *args: Any, **kwargs: Any) -> None:
        with self._watching_workers():
            super().update_policy_weights_(*args, **kwargs)

    def shutdown(self, *args: Any, read_state: bool = True, **kwargs: Any) -> None:
        """Stop the workers (after a worker died: kill the others at once, read no state)."""
        if not self.closed and self.dead_worker() is not None:
            read_state = False
            for proc in self.procs:
                if not proc._closed and proc.is_alive():
                    proc.kill()  # (they ignore SIGTERM, and their batch is of no use now)
        super().shutdown(*args, read_state=read_state, **kwargs)
        for scheme in (self._weight_sync_schemes or {}).values():
            scheme.shutdown()  # (see make_multi_collector)
        shutil.rmtree(self._fault_dir, ignore_errors=True)


def make_multi_collector(
    env: EnvBase,
    policy: nn.Module,
    make_env: Callable[[int, int], EnvBase] | None,
    *,
    workers: int,
    seed: int,
    frames_per_batch: int,
    total_frames: int,
    reset_at_each_iter: bool,
    overlap: bool = False,
) -> MultiProcessCollector:
    """``workers`` processes, each stepping ``make_env(env.num_envs / workers, its seed)``
    (``env`` is the main process's env of the full batch, used for its shape only). Weights go
    to the workers before every batch, or, with ``overlap``, when the caller says so
    (:class:`optionrl.train.overlap.OverlappedBatches`)."""
    fault_dir = Path(tempfile.mkdtemp(prefix="optionrl-workers-"))
    factories = worker_env_factories(
        env,
        make_env,
        backend="multi",
        workers=workers,
        seed=seed,
        frames_per_batch=frames_per_batch,
        fault_dir=fault_dir,
    )
    scheme = SharedMemWeightSyncScheme(atomic=True)
    try:
        with stop_signals_blocked():
            return MultiProcessCollector(
                factories,
                policy=policy,
                frames_per_batch=frames_per_batch,
                total_frames=total_frames,
                reset_at_each_iter=reset_at_each_iter,
                collector_class=WorkerCollector,
                cat_results=0,  # [n/workers, T] per worker -> [n, T], the single-process layout
                use_buffers=True,
                update_at_each_batch=not overlap,
                weight_sync_schemes={"policy": scheme},
                init_fn=ignore_stop_signals,
                num_threads=torch.get_num_threads(),  # keep torch_threads for the learner
                num_sub_threads=1,
                auto_register_policy_transforms=False,  # the apps add the option transforms
                fault_dir=fault_dir,
            )
    except BaseException:
        # now, not in the scheme's __del__: at interpreter exit that starts a queue thread and
        # hangs (torchrl 0.15)
        scheme.shutdown()
        shutil.rmtree(fault_dir, ignore_errors=True)
        raise
