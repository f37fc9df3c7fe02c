"""The trainer's collection: one run's collector on any backend, the state it must carry across
a resume, and (``collector.overlap``) the batch in flight.

:class:`Collection` is the one thing :class:`~optionrl.train.trainer.Trainer` asks for batches.
It builds the collector of ``collector.backend`` for the frames left (:mod:`.collectors`,
:mod:`.ray_collector`), applies a resumed or warm-started run's RNG and env task state once the
collector exists (building a collector resets its envs, so the state cannot go in earlier),
yields each batch with the stage index it was collected in, and reads the env task state that
checkpoints hold and evaluation starts from: the env's (``single``) or the workers' (``multi``,
``ray``; as they were before the batch in flight with overlap, :mod:`.overlap`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from tensordict import TensorDictBase
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import EnvBase

from optionrl.train.checkpoint import set_rng_state
from optionrl.train.collectors import WORKER_BACKENDS, WorkerHooks, make_multi_collector
from optionrl.train.overlap import OverlappedBatches
from optionrl.train.settings import TrainSettings, enable_compile
from optionrl.train.task_hooks import collect_task_state, restore_task_state, task_metrics

#: ``apply_stage(index)``: put the agent in stage ``index`` (None: the schedule's current one).
ApplyStage = Callable[[int | None], None]


class Collection:
    """Batches for one run, from the collector of ``settings.collector_backend``.

    Args:
        env: the training env (``single``; with ``multi`` and ``ray`` the workers build their
            own from ``settings.worker_env``, and ``env`` gives the specs only).
        policy: the acting policy.
        model: the module whose weights a batch in flight was dispatched with (overlap).
        settings: the run's settings.
        apply_stage: puts the agent in a stage (overlap dispatches each batch in its stage).
        stage_index: the schedule's current stage index.

    ``pending`` is what a resume (``{"rng", "env_task_state"[, "collector_workers"]}``) or a
    warm start (``{"warm_start": True, "env_task_state"[, "collector_workers"]}``: no RNG, this
    run keeps its own) leaves for the next collector; :meth:`open` applies and clears it.
    ``in_flight`` is an overlapped run's batch in flight, ``{"model", "stage"}`` (a checkpoint
    section).
    """

    def __init__(
        self,
        env: EnvBase,
        policy: nn.Module,
        model: nn.Module,
        settings: TrainSettings,
        *,
        apply_stage: ApplyStage,
        stage_index: Callable[[], int],
    ) -> None:
        self.env, self.policy, self.model, self.settings = env, policy, model, settings
        self._apply_stage, self._stage_index = apply_stage, stage_index
        self.pending: dict[str, Any] | None = None
        self.in_flight: dict[str, Any] | None = None
        self._workers: WorkerHooks | None = None  # the multi or ray backend's collector
        self._overlap: OverlappedBatches | None = None
        self._worker_state_before_flight: list[dict[str, Any]] | None = None

    @property
    def on_workers(self) -> bool:
        """Whether the envs step in worker processes (``multi``, ``ray``)."""
        return self.settings.collector_backend in WORKER_BACKENDS

    # ------------------------------------------------------------------ building
    def open(self, frames_done: int) -> Collector | WorkerHooks:
        """The collector for the frames left after ``frames_done``, with :attr:`pending`
        applied; a clear error when no full batch is left."""
        s = self.settings
        remaining = s.total_frames - frames_done
        if remaining < s.frames_per_batch:
            raise ValueError(
                f"nothing left to train: {frames_done} of total_frames={s.total_frames} done "
                f"(frames_per_batch={s.frames_per_batch}); raise total_frames to continue"
            )
        if self.on_workers:
            return self._open_workers(remaining)
        collector = Collector(
            self.env,
            self.policy,
            frames_per_batch=s.frames_per_batch,
            total_frames=remaining,
            reset_at_each_iter=s.reset_at_each_iter,
            auto_register_policy_transforms=False,  # the apps add the option transforms
            compile_policy=enable_compile() if s.compile else None,
        )
        if self.pending is not None:
            warm_start = self.pending.get("warm_start", False)  # (keeps this run's RNG)
            if not warm_start:
                set_rng_state(self.pending["rng"])
            restore_task_state(self.env, self.pending["env_task_state"], warm_start=warm_start)
            self.pending = None
        return collector

    def _open_workers(self, remaining: int) -> WorkerHooks:
        s = self.settings
        options: dict[str, Any] = {}
        make = make_multi_collector
        if s.collector_overlap:
            options["overlap"] = True
        if s.collector_backend == "ray":
            from optionrl.train.ray_collector import make_ray_collector  # needs ray installed

            make = make_ray_collector
            options["address"] = s.ray_address
        self._workers = make(
            self.env,
            self.policy,
            s.worker_env,
            workers=s.collector_workers,
            seed=s.seed,
            frames_per_batch=s.frames_per_batch,
            total_frames=remaining,
            reset_at_each_iter=s.reset_at_each_iter,
            **options,
        )
        if self.pending is not None:
            if not self.pending.get("warm_start", False):
                set_rng_state(self.pending["rng"])
            try:
                self._workers.load_worker_states(self.pending["collector_workers"])
            except BaseException:
                self._workers.shutdown()
                raise
            self.pending = None
        return self._workers

    def close(self, collector: Collector | WorkerHooks, keep_worker_state: bool = True) -> None:
        """Shut the collector down (the batch in flight, with overlap, is discarded: see
        :mod:`.overlap`); with ``keep_worker_state`` the workers' last state (multi, ray) is
        read first, for the checkpoint that follows."""
        if self._overlap is not None:
            self._overlap.close()
            self._overlap = None
        if isinstance(collector, WorkerHooks):
            collector.shutdown(read_state=keep_worker_state)
        else:
            collector.shutdown()

    # ------------------------------------------------------------------ batches
    def batches(self, collector: Collector | WorkerHooks) -> Iterator[tuple[TensorDictBase, int]]:
        """Each batch with the index of the stage it was collected in. Without overlap that is
        the current stage; with ``collector.overlap`` the first batch is dispatched here and
        every later one by :meth:`dispatch`, which the loop calls while the learner learns."""
        if self.settings.collector_overlap:
            self._overlap = OverlappedBatches(collector)
            self.dispatch(self.in_flight)  # (on resume: the checkpoint's batch in flight)
            while (batch := self._overlap.receive()) is not None:
                yield batch, self.in_flight["stage"]
        else:
            for batch in collector:
                yield batch, self._stage_index()

    @property
    def overlapped(self) -> bool:
        """Whether a batch is collected while the learner learns (:meth:`dispatch` is due)."""
        return self._overlap is not None

    def dispatch(self, record: dict[str, Any] | None = None) -> None:
        """Overlap: read the idle workers' state, then start the next batch with the current
        weights and stage, or with those of ``record`` (a resumed checkpoint's batch in
        flight), which this run then holds as its batch in flight."""
        self._worker_state_before_flight = self._workers.worker_states()
        held = None
        if record is None:
            record = {
                "model": {k: v.detach().clone() for k, v in self.model.state_dict().items()},
                "stage": self._stage_index(),
            }
        else:
            held = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
            self.model.load_state_dict(record["model"])
        self._apply_stage(record["stage"])
        self._overlap.dispatch()
        if held is not None:
            self.model.load_state_dict(held)
        self.in_flight = record

    # ------------------------------------------------------------------ state
    def task_metrics(self, batch: TensorDictBase) -> dict[str, float]:
        """The env's ``metrics()`` hooks after ``batch`` (over every worker's envs)."""
        if self._workers is not None:
            return self._workers.task_metrics(batch)
        return task_metrics(self.env, batch)

    def worker_states(self) -> list[dict[str, Any]] | None:
        """Each worker's task and RNG states (multi and ray backends; None for single)."""
        if not self.on_workers:
            return None
        if self._worker_state_before_flight is not None:
            return self._worker_state_before_flight  # (overlap: as before the batch in flight)
        if self._workers is not None:
            return self._workers.worker_states()
        return self.pending["collector_workers"] if self.pending else []

    def env_task_state(self, workers: list[dict[str, Any]] | None = None) -> dict[str, Any]:
        """The env task state that checkpoints hold and evaluation starts from: the env's
        (single backend) or worker 0's (multi, ray; every worker's is under
        ``collector_workers``)."""
        if not self.on_workers:
            return collect_task_state(self.env)
        workers = self.worker_states() if workers is None else workers
        return workers[0]["task_state"] if workers else collect_task_state(self.env)
