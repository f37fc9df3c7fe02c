"""Training loop: collect -> advantage -> epochs of minibatches -> log -> evaluate -> checkpoint.

:meth:`Trainer.train` is the readable loop; everything else is machinery behind named methods.
Resuming (:meth:`Trainer.load`) restores model, optimiser, stage schedule, counters, RNG states,
env task state (:mod:`optionrl.train.task_hooks`) and the logger, so a killed run continues where
its last checkpoint left it; with ``reset_at_each_iter=True`` the continuation is bit-identical
(with ``collector.backend=multi`` or ``ray`` too, for the same worker count:
:mod:`optionrl.train.collectors`; and with ``collector.overlap=true``:
:mod:`optionrl.train.overlap`).
"""

from __future__ import annotations

import logging
import signal
import time
from pathlib import Path
from typing import Any

from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.record.loggers import Logger
from tqdm import tqdm

from optionrl.stages import StageSchedule
from optionrl.train.algorithm import Algorithm
from optionrl.train.checkpointing import Checkpointing, RunAborted
from optionrl.train.coefficients import apply_coefficient_schedules
from optionrl.train.collection import Collection
from optionrl.train.collectors import CollectorWorkerDied
from optionrl.train.diagnostics import OptionHealth, episode_stats, option_stats
from optionrl.train.env_checks import NonFiniteObservation
from optionrl.train.evaluation import evaluate
from optionrl.train.learner import Learner
from optionrl.train.loggers import log_scalars
from optionrl.train.progress import progress_postfix, warn_if_not_logged
from optionrl.train.settings import TrainSettings
from optionrl.train.signals import GracefulStop, StopNow
from optionrl.train.task_hooks import restore_task_state

log = logging.getLogger(__name__)

#: Logged metrics that measure the clock, not the run: they differ between two otherwise
#: identical runs (and between a run and its resumed continuation). Per batch:
#: ``time/collect_s`` (waiting for the collector's batch), ``time/learn_s`` (advantages and the
#: epochs of updates), of which ``time/advantage_s`` the advantages, ``frames_per_s`` (the
#: batch's frames over collect and learn); ``wall_time_min`` the run's training clock so far.
CLOCK_METRICS = (
    "wall_time_min",
    "time/collect_s",
    "time/learn_s",
    "time/advantage_s",
    "frames_per_s",
)
#: The faults that end a run with :class:`RunAborted` (their messages name the env or worker).
RUN_FAULTS = (NonFiniteObservation, CollectorWorkerDied)


class Trainer(Checkpointing):
    """Owns the optimiser, counters and schedule of one run; see :meth:`train`."""

    def __init__(
        self,
        env: EnvBase,
        algorithm: Algorithm,
        schedule: StageSchedule,
        settings: TrainSettings,
        *,
        run_dir: str | Path,
        eval_env: EnvBase | None = None,
        logger: Logger | None = None,
        config: dict[str, Any] | None = None,
        overrides: list[str] | None = None,
        compat: dict[str, Any] | None = None,
    ) -> None:
        if algorithm.agent is None and len(schedule.stages) > 1:
            raise ValueError(
                f"algorithm {algorithm.name!r} has no option agent, so it cannot run the "
                f"{len(schedule.stages)}-stage schedule; use stage=single"
            )
        if settings.collector_overlap and getattr(algorithm.loss, "needs_behaviour_weights", False):
            raise ValueError(
                f"algorithm {algorithm.name!r} computes its off-policy inputs (the options not "
                "taken, the posteriors) with the learner's weights, which must be the ones that "
                "collected the batch; collector.overlap=true collects with the weights of one "
                "update before. Set collector.overlap=false (or algo.loss.eta=0)"
            )
        self.env, self.eval_env, self.algorithm = env, eval_env, algorithm
        self.schedule, self.settings, self.logger = schedule, settings, logger
        self.run_dir = Path(run_dir)
        self.config, self.overrides, self.compat = config or {}, overrides, compat or {}
        self.learner = Learner(algorithm, settings)
        self.optimizer = self.learner.optimizer
        self.frames = self.episodes = self.iteration = 0
        self.wall_time = 0.0  # seconds of training over all (resumed) invocations
        self.last_metrics: dict[str, float] = {}
        self.stop_reason: str | None = None  # why the last invocation ended (see finished())
        self.collection = Collection(
            env,
            algorithm.policy,
            algorithm.model,
            settings,
            apply_stage=self._apply_stage,
            stage_index=lambda: self.schedule.index,
        )
        self.option_health = OptionHealth()
        self._apply_stage()

    # ------------------------------------------------------------------ the loop
    def train(self) -> dict[str, float]:
        """Run until ``total_frames``, ``max_iterations`` more iterations, ``max_minutes`` more
        minutes of wall clock, until the logged metric ``stop_when`` is >= 1 (e.g.
        ``task_passed_final``), or until a SIGTERM/SIGINT (:mod:`optionrl.train.signals`),
        whichever comes first; return the last metrics (with ``stopped_by_signal`` after a
        signal). Evaluates every ``eval_every`` iterations and after the last one; ends with a
        checkpoint, except when it raises :class:`RunAborted`: after a second stop signal
        (:class:`~optionrl.train.signals.StopNow`; a checkpoint being written is completed
        first) or a fault of :data:`RUN_FAULTS`, the last good checkpoint
        (:attr:`last_checkpoint`) stays as it was."""
        if self.finished():
            log.warning(
                "nothing to do: the run already ended at %d frames (%s); raise total_frames "
                "(or change stop_when) to train on",
                self.frames,
                self.stop_reason,
            )
            return self.last_metrics
        with GracefulStop(lost=self.lost_by_stopping_now) as stop:
            try:
                return self._train(stop)
            except StopNow as now:
                name = signal.Signals(now.signum).name
                raise RunAborted(
                    self.aborted(f"Second {name}: the run stopped at once."),
                    exit_code=128 + now.signum,
                ) from None
            except RUN_FAULTS as err:
                raise RunAborted(self.aborted(str(err))) from err

    def finished(self) -> bool:
        """Whether the run reached its end under the current settings: ``total_frames``, or the
        ``stop_when`` metric it stopped on. (Budgets of one invocation, ``max_minutes`` and
        ``max_iterations``, and stop signals leave it unfinished: a resume continues it.)"""
        s = self.settings
        return self.frames >= s.total_frames or (
            s.stop_when is not None and self.stop_reason == f"stop_when={s.stop_when}"
        )

    def _stop_reason(
        self, metrics: dict[str, float], start: int, start_wall_time: float, signum: int | None
    ) -> str | None:
        """Why the run stops after this iteration (the first limit reached), or None."""
        s = self.settings
        if self.frames >= s.total_frames:
            return "total_frames"
        if s.stop_when is not None and metrics.get(s.stop_when, 0.0) >= 1.0:
            return f"stop_when={s.stop_when}"
        if s.max_iterations is not None and self.iteration - start >= s.max_iterations:
            return "max_iterations"
        if s.max_minutes is not None and self.wall_time - start_wall_time >= 60 * s.max_minutes:
            return "max_minutes"
        if signum is not None:
            return f"signal {signal.Signals(signum).name}"
        return None

    def _train(self, stop: GracefulStop) -> dict[str, float]:
        collector = self.collection.open(self.frames)
        try:
            self._loop(collector, stop)
        except BaseException:  # (no checkpoint follows: the workers' state is not read)
            self.collection.close(collector, keep_worker_state=False)
            raise
        self.collection.close(collector)
        if stop.signal is not None:
            self.last_metrics["stopped_by_signal"] = float(stop.signal)
        with stop.deferred():
            path = self.save()
        if stop.signal is not None:
            log.warning(
                "stopped by %s at %d frames; checkpoint %s; continue with resume=%s (or "
                "resume=auto with the same run_dir)",
                signal.Signals(stop.signal).name,
                self.frames,
                path,
                path,
            )
        return self.last_metrics

    def _loop(self, collector: Collector, stop: GracefulStop) -> None:
        s = self.settings
        bar = tqdm(total=s.total_frames, initial=self.frames, disable=not s.progress_bar)
        start, start_wall_time, clock = self.iteration, self.wall_time, time.monotonic()
        shown: dict[str, str] = {}  # the progress bar's last finished return and task level
        waiting_since = clock
        for batch, stage in self.collection.batches(collector):
            received = time.monotonic()
            self.iteration += 1
            self.frames += batch.numel()
            metrics = self.batch_metrics(batch, stage)  # (reads the idle workers' hooks)
            if self.collection.overlapped:
                self.collection.dispatch()  # the next batch: the current weights and stage
            metrics |= apply_coefficient_schedules(
                self.algorithm.loss, self.algorithm.coefficient_schedules, self.frames
            )
            metrics |= self._learn_in_stage(batch, stage)
            learned = time.monotonic()
            metrics |= {
                "time/collect_s": received - waiting_since,
                "time/learn_s": learned - received,
                "frames_per_s": batch.numel() / (learned - waiting_since),
            }
            self.episodes += int(metrics.get("episodes", 0))
            if self.schedule.update(self.frames, self.episodes, metrics):
                self._apply_stage()
            if self.iteration == start + 1:
                warn_if_not_logged(s.stop_when, metrics)
            now = time.monotonic()
            self.wall_time, clock = self.wall_time + now - clock, now
            self.stop_reason = self._stop_reason(metrics, start, start_wall_time, stop.signal)
            last = self.stop_reason is not None
            # (no evaluation after a stop signal: a pre-empted job has seconds, not minutes)
            evaluate_now = self.iteration % s.eval_every == 0 or last if s.eval_every else False
            if evaluate_now and stop.signal is None:
                metrics |= self.evaluate()
            metrics |= {
                "stage": float(self.schedule.index),
                "episodes_total": self.episodes,
                "wall_time_min": self.wall_time / 60,
            }
            log_scalars(self.logger, metrics, step=self.frames)
            self.last_metrics = metrics
            bar.update(batch.numel())
            bar.set_postfix(progress_postfix(metrics, self.schedule.current.name, shown))
            if self.iteration % s.checkpoint_every == 0:
                with stop.deferred():
                    self.save()
            if last:
                break
            waiting_since = time.monotonic()
        bar.close()

    def learn(self, batch: TensorDictBase) -> dict[str, float]:
        """One batch's updates (:meth:`Learner.learn <optionrl.train.learner.Learner.learn>`)."""
        return self.learner.learn(batch)

    def batch_metrics(self, batch: TensorDictBase, stage: int | None = None) -> dict[str, float]:
        """Episode stats, option diagnostics and env task metrics of one batch, collected in
        stage ``stage`` (default: the current one; a forced option is not a health signal)."""
        metrics = episode_stats(batch)
        if self.algorithm.n_options is not None:
            metrics |= option_stats(batch, self.algorithm.n_options)
            index = self.schedule.index if stage is None else stage
            forced = self.schedule.stages[index].behaviour.fixed_option is not None
            metrics |= self.option_health.update(metrics, forced=forced)
        return metrics | self.collection.task_metrics(batch)

    def evaluate(self) -> dict[str, float]:
        """Deterministic evaluation on the eval env, on the training env's current task."""
        if self.eval_env is None:
            return {}
        restore_task_state(self.eval_env, self.collection.env_task_state())
        self.eval_env.set_seed(self.settings.eval_seed)
        return evaluate(
            self.eval_env,
            self.algorithm.policy,
            max_steps=self.settings.eval_max_steps,
            episodes=self.settings.eval_episodes,
            n_options=self.algorithm.n_options,
        )

    # ------------------------------------------------------------------ stages
    def _apply_stage(self, index: int | None = None) -> None:
        """Put the agent in the current stage (or in stage ``index``)."""
        if self.algorithm.agent is not None:
            self.schedule.apply(self.algorithm.agent, index)

    def _learn_in_stage(self, batch: TensorDictBase, stage: int) -> dict[str, float]:
        """Learn ``batch`` in the stage it was collected in, then act in the current one again.

        The agent is in the current stage between iterations (put there at the start, after a
        resume or warm start, and at every transition), so without overlap, where every batch is
        collected in the current stage, nothing is applied here; with ``collector.overlap`` a
        batch dispatched before a transition is learned in the stage before it.
        """
        if stage == self.schedule.index:
            return self.learn(batch)
        self._apply_stage(stage)
        try:
            return self.learn(batch)
        finally:
            self._apply_stage()
