"""``collector.backend=ray``: the ``multi`` backend's workers as Ray actors (TorchRL's
``RayCollector``, synchronous), on this machine or across a Ray cluster.

``collector.workers`` actors each run a :class:`~optionrl.train.collector_workers.WorkerCollector`
stepping ``make_env(env.num_envs / workers, its seed)`` (the same :class:`WorkerEnv` factories
and :func:`worker_seeds` as ``multi``). The collection is synchronous, as with ``multi``: before
every batch the main process pushes the weights it just learned (TorchRL's
``RayWeightSyncScheme``: a Gloo process group of the learner and the workers) and, when it
changed, the policy's stage behaviour as data (:class:`WorkerHooks`), then every worker collects
``frames_per_batch / workers`` frames of whole steps and the main process waits for all of them.
The batch has the single-process layout ``[env.num_envs, T]``: worker ``i``'s envs are rows
``i * n/workers`` to ``(i + 1) * n/workers - 1``. For a fixed seed and worker count a run
collects the same batches as with ``multi``, and the workers' task state and RNG states reach
checkpoints and ``resume=`` through the same hooks, so a resumed run is bit-identical (with
``reset_at_each_iter=true``) as with ``multi``.

The Ray instance: a process already connected to Ray (a job of ``hydra/launcher=ray``, a
notebook after ``ray.init``) uses that connection. Otherwise ``collector.ray_address`` says
where: null starts a local instance for the run (shut down at its end); ``auto`` attaches to the
cluster that ``ray start --head`` started on this machine (or ``RAY_ADDRESS``); ``host:port``
or ``ray://host:port`` to that cluster. Every worker reserves one CPU: the run waits at most
:data:`START_TIMEOUT_S` for the cluster to offer ``workers`` CPUs, then fails saying so.

Stop signals: the actors run in process groups of their own; a local instance's daemons start
with SIGINT/SIGTERM blocked (:func:`~optionrl.train.collector_workers.stop_signals_blocked`),
and the SIGTERM crash handler that ``ray.init`` installs is replaced by the trainer's again
(:func:`stop_handlers_kept`). So a Ctrl-C or a SIGTERM to the run's whole process group reaches
only the main process's graceful stop (:mod:`optionrl.train.signals`), which ends in one
checkpoint holding every worker's state. Were the workers gone by then (a failed cluster), the
checkpoint holds their state as read after the last batch
(:meth:`RayWorkersCollector.worker_states`): the same state, as workers only change it while
collecting.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs import EnvBase

from optionrl.train.collector_workers import (
    WorkerCollector,
    stop_signals_blocked,
    worker_env_factories,
)
from optionrl.train.collectors import WorkerHooks
from optionrl.train.signals import STOP_SIGNALS

try:
    import ray
    from ray.exceptions import GetTimeoutError
    from ray.util.placement_group import (
        PlacementGroup,
        placement_group,
        remove_placement_group,
    )
    from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy
    from torchrl.collectors.distributed import RayCollector
except ImportError as err:  # pragma: no cover - the message tells what to install
    raise ImportError(
        "collector.backend=ray needs Ray: pip install 'optionrl[distributed]'"
    ) from err

log = logging.getLogger(__name__)

#: The batch entry of TorchRL's trajectory ids.
TRAJ_IDS = ("collector", "traj_ids")
#: Seconds a run waits for the cluster to offer one CPU per worker before it gives up.
START_TIMEOUT_S = 600.0


def ray_init_kwargs(address: str | None, workers: int) -> dict[str, Any]:
    """``ray.init`` arguments of ``collector.ray_address``: attach to ``address``, or (None)
    start a local instance with this machine's CPUs, at least one per worker (workers then
    share cores, as ``multi``'s processes do)."""
    if address is None:
        return {
            "address": "local",
            "num_cpus": max(os.cpu_count() or 1, workers),
            "include_dashboard": False,
        }
    return {"address": address}


@contextmanager
def stop_handlers_kept() -> Iterator[None]:
    """Keep this process's SIGINT/SIGTERM handlers (the trainer's graceful stop) across the
    block: ``ray.init`` installs Ray's crash handler for SIGTERM, which aborts the process."""
    main = threading.current_thread() is threading.main_thread()
    previous = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS} if main else {}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            if handler is not None:
                signal.signal(signum, handler)


def reserve_workers(workers: int, timeout: float) -> PlacementGroup:
    """One CPU for each worker, all at once (a placement group: a synchronous collection needs
    every worker); ``RuntimeError`` when the cluster has not offered them within ``timeout``
    seconds."""
    group = placement_group([{"CPU": 1}] * workers, strategy="PACK")
    try:
        ray.get(group.ready(), timeout=timeout)
    except GetTimeoutError:
        remove_placement_group(group)
        cpus = ray.cluster_resources().get("CPU", 0)
        raise RuntimeError(
            f"collector.workers={workers} Ray workers need {workers} CPUs, but the Ray cluster "
            f"({cpus:g} CPUs, {ray.available_resources().get('CPU', 0):g} free) did not offer "
            f"them within {timeout:g} s; lower collector.workers or add nodes"
        ) from None
    return group


class RayWorkerCollector(WorkerCollector):
    """:class:`WorkerCollector` as a Ray actor, with a one-line ``repr``: Ray names each line
    an actor logs by it (a ``Collector``'s own ``repr`` spans dozens of lines)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(worker={self.worker_idx})"


class RayWorkersCollector(WorkerHooks, RayCollector):
    """TorchRL's ``RayCollector`` (synchronous) of :class:`WorkerCollector` actors for the
    trainer: batches in the single-process layout, weights (and a changed stage behaviour) pushed
    before every batch, the workers' task state, RNG states and metrics between batches
    (:class:`WorkerHooks`).

    Build it with :func:`make_ray_collector`; it releases the workers' placement group, and
    the Ray instance if it started one, when it shuts down.
    """

    def __init__(
        self, *args: Any, workers_group: PlacementGroup, owns_ray: bool, **kwargs: Any
    ) -> None:
        self._workers_group, self._owns_ray = workers_group, owns_ray
        self._last_states: list[dict[str, Any]] | None = None
        super().__init__(*args, **kwargs)

    @property
    def workers_closed(self) -> bool:
        return not getattr(self, "_remote_collectors", None)

    def iterator(self) -> Iterator[TensorDictBase]:
        """Batches of ``[env.num_envs, T]`` (RayCollector stacks the workers' ``[n/workers, T]``
        batches into ``[workers, n/workers, T]``), with trajectory ids unique over the workers
        (each worker numbers its own: worker ``i``'s id ``k`` becomes ``k * workers + i``); the
        workers' state is read after each batch."""
        for batch in super().iterator():
            self._last_states = self.map_fn("worker_state")
            ids = batch.get(TRAJ_IDS)
            worker = torch.arange(self.num_workers).view(-1, *[1] * (ids.ndim - 1))
            batch.set(TRAJ_IDS, ids * self.num_workers + worker)
            yield batch.flatten(0, 1)

    def worker_states(self) -> list[dict[str, Any]]:
        """Each worker's task state and RNG states: read now while the workers run, else those
        read at shutdown, else (the workers died before shutdown, e.g. with their cluster)
        those read after the last batch."""
        if self.workers_closed and self._final_state is None and self._last_states is not None:
            return self._last_states
        return super().worker_states()

    def load_worker_states(self, states: list[dict[str, Any]]) -> None:
        super().load_worker_states(states)
        self._last_states = states

    def stop_remote_collectors(self) -> None:
        """Stop the actors, then free the CPUs their placement group reserved."""
        super().stop_remote_collectors()
        if self._workers_group is not None:
            try:
                remove_placement_group(self._workers_group)
            except Exception as err:  # the cluster is gone already
                log.warning("could not free the Ray workers' placement group: %s", err)
            self._workers_group = None

    def shutdown(self, *args: Any, **kwargs: Any) -> None:
        super().shutdown(*args, **kwargs)
        if self._owns_ray:
            self._owns_ray = False
            ray.shutdown()


def make_ray_collector(
    env: EnvBase,
    policy: nn.Module,
    make_env: Callable[[int, int], EnvBase] | None,
    *,
    workers: int,
    seed: int,
    frames_per_batch: int,
    total_frames: int,
    reset_at_each_iter: bool,
    address: str | None = None,
    start_timeout: float = START_TIMEOUT_S,
    overlap: bool = False,
) -> RayWorkersCollector:
    """``workers`` Ray actors, each stepping ``make_env(env.num_envs / workers, its seed)``
    (``env`` is the main process's env of the full batch, used for its shape only), on the Ray
    instance of ``address`` (:func:`ray_init_kwargs`; ignored when this process is connected to
    Ray already). The weights are synchronised once before this returns, then before every
    batch, or, with ``overlap``, when the caller says so
    (:class:`optionrl.train.overlap.OverlappedBatches`)."""
    factories = worker_env_factories(
        env,
        make_env,
        backend="ray",
        workers=workers,
        seed=seed,
        frames_per_batch=frames_per_batch,
    )
    owns_ray = not ray.is_initialized()
    if owns_ray:
        # the local instance's daemons start with SIGINT/SIGTERM blocked, so that a signal to
        # the process group leaves them (and the workers) up until the final checkpoint
        with stop_handlers_kept(), stop_signals_blocked():
            ray.init(**ray_init_kwargs(address, workers))
    else:
        log.info("collector.backend=ray: using this process's Ray connection")
    group = collector = None
    try:
        group = reserve_workers(workers, start_timeout)
        remote = [
            {"num_cpus": 1, "scheduling_strategy": PlacementGroupSchedulingStrategy(group, i)}
            for i in range(workers)
        ]
        collector = RayWorkersCollector(
            factories,
            policy=policy,
            workers_group=group,
            owns_ray=owns_ray,
            frames_per_batch=frames_per_batch,
            total_frames=total_frames,
            reset_at_each_iter=reset_at_each_iter,
            collector_class=RayWorkerCollector,
            collector_kwargs={"auto_register_policy_transforms": False},  # the apps add them
            remote_configs=remote,
            sync=True,
            update_after_each_batch=not overlap,
        )
        collector.update_policy_weights_()  # connects the weight sync (before the first batch)
    except BaseException:
        if collector is not None:
            collector.shutdown()  # frees the placement group, ends the Ray instance it owns
        else:
            if group is not None:
                remove_placement_group(group)
            if owns_ray:
                ray.shutdown()
        raise
    return collector
