"""Overlapped collection (``collector.overlap=true`` with ``collector.backend=multi`` or
``ray``): the workers collect batch k+1 while the learner learns batch k.

Without overlap (the default) collection and learning take turns: the workers wait while the
learner learns, and the learner waits while they collect, so one run cannot keep two cores busy
(``docs/scaling.md``). With overlap the trainer dispatches batch k+1 as soon as batch k has
arrived, with the weights it holds *before* learning batch k. The behaviour policy therefore
lags the learner by one update: batch k is collected with the weights learned from batches
1..k-2 and learned on top of those learned from 1..k-1. PPO's clipped ratio is taken against
the batch's own recorded log-probabilities, so the update stays a trust-region step around the
policy that acted (as in asynchronous PPO variants); the first update of every batch simply
starts one update away from ratio 1.

What the trainer guarantees with overlap (:class:`~optionrl.train.trainer.Trainer`):

- every batch is learned under the stage it was collected in; a stage switch decided after
  batch k takes effect from batch k+2, the first batch dispatched after it;
- the workers' task state, RNG states and ``metrics()`` hooks are read between "batch k
  arrived" and "batch k+1 dispatched", when the workers are idle, so checkpoints, evaluation and
  logs see the state after batch k exactly as without overlap;
- a checkpoint written after learning batch k also holds the weights and stage batch k+1 was
  dispatched with, and a resume dispatches it again with those: the continuation is
  bit-identical to the uninterrupted run (with ``reset_at_each_iter=True``, as without
  overlap). The batch in flight when a run stops is discarded, not learned.
"""

from __future__ import annotations

import threading

from tensordict import TensorDictBase

from optionrl.train.collectors import WorkerHooks


class OverlappedBatches:
    """One batch in flight on a collector of :class:`~optionrl.train.collectors.WorkerHooks`
    workers that does not push weights itself (``MultiSyncCollector``'s
    ``update_at_each_batch``, ``RayCollector``'s ``update_after_each_batch`` off):
    :meth:`dispatch` pushes the main process's weights and plain policy attributes to the idle
    workers and starts their next batch on a background thread; :meth:`receive` waits for it.

    The background thread only asks the workers for their next batch and waits for it
    (TorchRL's own batch loop), so the learner keeps the main thread and its cores.
    """

    def __init__(self, collector: WorkerHooks) -> None:
        if any(getattr(collector, f"update_{when}_each_batch", False) for when in ("at", "after")):
            raise ValueError(
                "OverlappedBatches needs a collector that does not push weights before each "
                "batch itself: they are pushed at dispatch, before the learner changes them"
            )
        self.collector = collector
        self._batches = iter(collector)
        self._thread: threading.Thread | None = None
        self._outcome: tuple[str, object] = ("end", None)

    @property
    def in_flight(self) -> bool:
        return self._thread is not None

    def dispatch(self) -> None:
        """Push the weights and policy attributes, then start the next batch."""
        if self._thread is not None:
            raise RuntimeError("a batch is already in flight; receive() it first")
        self.collector.update_policy_weights_()
        self._thread = threading.Thread(target=self._collect, name="optionrl-collect", daemon=True)
        self._thread.start()

    def _collect(self) -> None:
        try:
            self._outcome = ("batch", next(self._batches))
        except StopIteration:
            self._outcome = ("end", None)
        except BaseException as err:  # re-raised in the main thread by receive()
            self._outcome = ("error", err)

    def receive(self) -> TensorDictBase | None:
        """The batch in flight, copied out of the collector's reused buffers; None when the
        collector has collected its ``total_frames``."""
        if self._thread is None:
            raise RuntimeError("no batch in flight; dispatch() one first")
        self._thread.join()
        self._thread = None
        kind, value = self._outcome
        self._outcome = ("end", None)
        if kind == "error":
            raise value  # type: ignore[misc]
        return None if kind == "end" else value.clone()  # type: ignore[union-attr]

    def close(self) -> None:
        """Wait for the batch in flight, if any (the workers can only shut down when idle)."""
        if self._thread is not None:
            self._thread.join()
            self._thread = None
