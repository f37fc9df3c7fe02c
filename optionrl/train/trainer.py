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

import json
import logging
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.record.loggers import Logger
from tqdm import tqdm

from optionrl.stages import StageSchedule
from optionrl.train.algorithms import Algorithm
from optionrl.train.checkpoint import (
    CheckpointError,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from optionrl.train.coefficients import apply_coefficient_schedules
from optionrl.train.collectors import (
    WORKER_BACKENDS,
    CollectorWorkerDied,
    WorkerHooks,
    make_multi_collector,
)
from optionrl.train.diagnostics import OptionHealth, episode_stats, option_stats
from optionrl.train.env_checks import NonFiniteObservation
from optionrl.train.evaluation import evaluate
from optionrl.train.learner import Learner
from optionrl.train.loggers import log_scalars
from optionrl.train.overlap import OverlappedBatches
from optionrl.train.progress import progress_postfix, warn_if_not_logged
from optionrl.train.settings import TrainSettings, enable_compile
from optionrl.train.signals import GracefulStop, StopNow
from optionrl.train.task_hooks import (
    collect_task_state,
    restore_task_state,
    task_metrics,
    task_state_owners,
)

log = logging.getLogger(__name__)

CHECKPOINT_SECTIONS = ("model", "optimizer", "schedule", "counters", "rng", "env_task_state")
#: The checkpoint section of an overlapped run (``collector.overlap=true``): the weights and the
#: stage index the batch after the checkpoint is (or would be) dispatched with.
OVERLAP_SECTION = "collector_overlap"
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
#: What :meth:`Trainer.warm_start` reads of another run's checkpoint.
WARM_START_SECTIONS = ("model", "compat", "algorithm", "env_task_state")


class RunAborted(RuntimeError):
    """The run ended before its end (a second stop signal, a non-finite observation, a dead
    collector worker) without a checkpoint of its last progress. The message is one paragraph:
    what happened, what is lost, where the last good checkpoint is and how to continue;
    :attr:`exit_code` is the app's (``128 + signum`` after a signal, else 1)."""

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        self.exit_code = exit_code


#: The faults that end a run with :class:`RunAborted` (their messages name the env or worker).
RUN_FAULTS = (NonFiniteObservation, CollectorWorkerDied)


class Trainer:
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
        self._pending: dict[str, Any] | None = None  # RNG/env state applied after collector init
        self._workers: WorkerHooks | None = None  # the multi or ray backend's collector
        self._overlap: OverlappedBatches | None = None  # collector.overlap: the batch in flight
        #: collector.overlap: the weights and stage index of the batch in flight (a checkpoint
        #: section), and the workers' state read before it was dispatched.
        self._in_flight: dict[str, Any] | None = None
        self._worker_state_before_flight: list[dict[str, Any]] | None = None
        self.option_health = OptionHealth()
        #: This run's last good checkpoint and the frames it holds: the last one written, or the
        #: one the run resumed from (None before either).
        self.last_checkpoint: tuple[Path, int] | None = None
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
        with GracefulStop(lost=self._lost_by_stopping_now) as stop:
            try:
                return self._train(stop)
            except StopNow as now:
                name = signal.Signals(now.signum).name
                raise RunAborted(
                    self._aborted(f"Second {name}: the run stopped at once."),
                    exit_code=128 + now.signum,
                ) from None
            except RUN_FAULTS as err:
                raise RunAborted(self._aborted(str(err))) from err

    def _lost_by_stopping_now(self) -> str:
        """What ending the run now, without a checkpoint, loses (for the first signal's
        warning)."""
        if self.last_checkpoint is None:
            return f"all of it: this run has no checkpoint yet ({self.frames} frames so far)"
        path, frames = self.last_checkpoint
        if frames == self.frames:
            return f"the batch in progress only: checkpoint {path} holds all {frames} frames"
        return (
            f"the training since checkpoint {path} ({frames} frames; the run is at {self.frames})"
        )

    def _aborted(self, what: str) -> str:
        """The message of a run that ended early by ``what``: what is lost, where the last good
        checkpoint is and the command that continues from it."""
        if self.last_checkpoint is None:
            return (
                f"{what} This run had no checkpoint yet, so its {self.frames} frames are lost; "
                "run the same command again to start over."
            )
        path, frames = self.last_checkpoint
        resume = f"`optionrl-train resume={path}` (or resume=auto with the same run_dir)"
        if frames == self.frames:
            return (
                f"{what} Nothing trained is lost: the last good checkpoint {path} holds all "
                f"{frames} frames; continue with {resume}."
            )
        return (
            f"{what} The training since the last good checkpoint is lost (the run was at "
            f"{self.frames} frames, checkpoint {path} holds {frames}); continue from it with "
            f"{resume}."
        )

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
        collector = self._make_collector()
        try:
            self._loop(collector, stop)
        except BaseException:  # (no checkpoint follows: the workers' state is not read)
            self._close_collector(collector, keep_worker_state=False)
            raise
        self._close_collector(collector)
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
        for batch, stage in self._collected(collector):
            received = time.monotonic()
            self.iteration += 1
            self.frames += batch.numel()
            self._apply_stage(stage)  # the stage the batch was collected in
            metrics = self.batch_metrics(batch)  # (reads the idle workers' hooks)
            if self._overlap is not None:
                self._dispatch()
                self._apply_stage(stage)
            metrics |= apply_coefficient_schedules(
                self.algorithm.loss, self.algorithm.coefficient_schedules, self.frames
            )
            metrics |= self.learn(batch)
            self._apply_stage()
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

    def _close_collector(
        self, collector: Collector | WorkerHooks, keep_worker_state: bool = True
    ) -> None:
        """Shut the collector down (the batch in flight, with overlap, is discarded: see
        overlap.py); with ``keep_worker_state`` the workers' last state (multi, ray) is read
        first, for the checkpoint that follows."""
        if self._overlap is not None:
            self._overlap.close()
            self._overlap = None
        if isinstance(collector, WorkerHooks):
            collector.shutdown(read_state=keep_worker_state)
        else:
            collector.shutdown()

    def _collected(self, collector: Collector) -> Iterator[tuple[TensorDictBase, int]]:
        """Each batch with the index of the stage it was collected in. Without overlap that is
        the current stage; with ``collector.overlap`` the first batch is dispatched here and
        every later one by :meth:`_dispatch` in the loop, while the learner learns."""
        if self.settings.collector_overlap:
            self._overlap = OverlappedBatches(collector)
            self._dispatch(self._in_flight)  # (on resume: the checkpoint's batch in flight)
            while (batch := self._overlap.receive()) is not None:
                yield batch, self._in_flight["stage"]
        else:
            for batch in collector:
                yield batch, self.schedule.index

    def _dispatch(self, record: dict[str, Any] | None = None) -> None:
        """Overlap: read the idle workers' state, then start the next batch with the current
        weights and stage, or with those of ``record`` (a resumed checkpoint's batch in
        flight), which this run then holds as its batch in flight."""
        self._worker_state_before_flight = self._workers.worker_states()
        model = self.algorithm.model
        held = None
        if record is None:
            record = {
                "model": {k: v.detach().clone() for k, v in model.state_dict().items()},
                "stage": self.schedule.index,
            }
        else:
            held = {k: v.detach().clone() for k, v in model.state_dict().items()}
            model.load_state_dict(record["model"])
        self._apply_stage(record["stage"])
        self._overlap.dispatch()
        if held is not None:
            model.load_state_dict(held)
        self._in_flight = record

    def learn(self, batch: TensorDictBase) -> dict[str, float]:
        """One batch's updates (:meth:`Learner.learn <optionrl.train.learner.Learner.learn>`)."""
        return self.learner.learn(batch)

    def batch_metrics(self, batch: TensorDictBase) -> dict[str, float]:
        """Episode stats, option diagnostics and env task metrics of one batch."""
        metrics = episode_stats(batch)
        if self.algorithm.n_options is not None:
            metrics |= option_stats(batch, self.algorithm.n_options)
            forced = self.algorithm.agent.executor.fixed_option is not None
            metrics |= self.option_health.update(metrics, forced=forced)
        if self._workers is not None:
            return metrics | self._workers.task_metrics(batch)
        return metrics | task_metrics(self.env, batch)

    def evaluate(self) -> dict[str, float]:
        """Deterministic evaluation on the eval env, on the training env's current task."""
        if self.eval_env is None:
            return {}
        restore_task_state(self.eval_env, self._env_task_state())
        self.eval_env.set_seed(self.settings.eval_seed)
        return evaluate(
            self.eval_env,
            self.algorithm.policy,
            max_steps=self.settings.eval_max_steps,
            episodes=self.settings.eval_episodes,
            n_options=self.algorithm.n_options,
        )

    # ------------------------------------------------------------------ machinery
    def _apply_stage(self, index: int | None = None) -> None:
        """Put the agent in the current stage (or in stage ``index``)."""
        if self.algorithm.agent is not None:
            self.schedule.apply(self.algorithm.agent, index)

    def _make_collector(self) -> Collector | WorkerHooks:
        s = self.settings
        remaining = s.total_frames - self.frames
        if remaining < s.frames_per_batch:
            raise ValueError(
                f"nothing left to train: {self.frames} of total_frames={s.total_frames} done "
                f"(frames_per_batch={s.frames_per_batch}); raise total_frames to continue"
            )
        if s.collector_backend in WORKER_BACKENDS:
            return self._make_worker_collector(remaining)
        collector = Collector(
            self.env,
            self.algorithm.policy,
            frames_per_batch=s.frames_per_batch,
            total_frames=remaining,
            reset_at_each_iter=s.reset_at_each_iter,
            auto_register_policy_transforms=False,  # the apps add the option transforms
            compile_policy=enable_compile() if s.compile else None,
        )
        if self._pending is not None:
            warm_start = self._pending.get("warm_start", False)  # (keeps this run's RNG)
            if not warm_start:
                set_rng_state(self._pending["rng"])
            restore_task_state(self.env, self._pending["env_task_state"], warm_start=warm_start)
            self._pending = None
        return collector

    def _make_worker_collector(self, remaining: int) -> WorkerHooks:
        s = self.settings
        options: dict[str, Any] = {}
        make = make_multi_collector
        if s.collector_overlap:
            options["overlap"] = True
        if s.collector_backend == "ray":
            from optionrl.train.ray_collector import make_ray_collector  # needs ray installed

            make = make_ray_collector
            options["address"] = self.config.get("collector", {}).get("ray_address")
        self._workers = make(
            self.env,
            self.algorithm.policy,
            s.worker_env,
            workers=s.collector_workers,
            seed=s.seed,
            frames_per_batch=s.frames_per_batch,
            total_frames=remaining,
            reset_at_each_iter=s.reset_at_each_iter,
            **options,
        )
        if self._pending is not None:
            if not self._pending.get("warm_start", False):
                set_rng_state(self._pending["rng"])
            try:
                self._workers.load_worker_states(self._pending["collector_workers"])
            except BaseException:
                self._workers.shutdown()
                raise
            self._pending = None
        return self._workers

    def _worker_states(self) -> list[dict[str, Any]] | None:
        """Each worker's task and RNG states (multi and ray backends; None for single)."""
        if self.settings.collector_backend not in WORKER_BACKENDS:
            return None
        if self._worker_state_before_flight is not None:
            return self._worker_state_before_flight  # (overlap: as before the batch in flight)
        if self._workers is not None:
            return self._workers.worker_states()
        return self._pending["collector_workers"] if self._pending else []

    def _env_task_state(self, workers: list[dict[str, Any]] | None = None) -> dict[str, Any]:
        """The env task state that checkpoints hold and evaluation starts from: the env's
        (single backend) or worker 0's (multi, ray; every worker's is under
        ``collector_workers``)."""
        if self.settings.collector_backend not in WORKER_BACKENDS:
            return collect_task_state(self.env)
        workers = self._worker_states() if workers is None else workers
        return workers[0]["task_state"] if workers else collect_task_state(self.env)

    def state_dict(self) -> dict[str, Any]:
        workers = self._worker_states()
        extra = {} if workers is None else {"collector_workers": workers}
        if self.settings.collector_overlap:
            extra[OVERLAP_SECTION] = self._in_flight
        return {
            "model": self.algorithm.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "schedule": self.schedule.state_dict(),
            "counters": {
                "frames": self.frames,
                "episodes": self.episodes,
                "iteration": self.iteration,
                "wall_time": self.wall_time,
            },
            "rng": rng_state(),
            "option_health": self.option_health.state_dict(),
            "env_task_state": self._env_task_state(workers),
            **extra,
            "logger": self.logger.state_dict() if hasattr(self.logger, "state_dict") else None,
            "config": self.config,
            "overrides": self.overrides,
            "compat": self.compat,
            "algorithm": self.algorithm.name,
            "stop_reason": self.stop_reason,
            "metrics": self.last_metrics,
        }

    def _load_in_flight(self, state: dict[str, Any], path: str | Path) -> None:
        """The batch in flight of an overlapped run's checkpoint (:mod:`~.overlap`); a refusal
        when the checkpoint and this run disagree on ``collector.overlap``."""
        overlap = self.settings.collector_overlap
        if (OVERLAP_SECTION in state) != overlap:
            written = "with" if OVERLAP_SECTION in state else "without"
            raise CheckpointError(
                f"checkpoint {path} was written {written} collector.overlap, this run has "
                f"collector.overlap={str(overlap).lower()}; resume with the collector settings "
                "the run was started with"
            )
        # (None: the run stopped before its first batch; the next is dispatched as new)
        self._in_flight = state.get(OVERLAP_SECTION)

    def save(self) -> Path:
        """Write ``checkpoints/last.pt`` atomically (and a numbered copy every ``keep_every``)."""
        state = self.state_dict()
        directory = self.run_dir / "checkpoints"
        path = save_checkpoint(directory / "last.pt", state)
        self.last_checkpoint = (path, self.frames)
        keep = self.settings.keep_every
        if keep and self.iteration % keep == 0:
            save_checkpoint(directory / f"iter_{self.iteration:06d}.pt", state)
        (self.run_dir / "last_metrics.json").write_text(json.dumps(self.last_metrics, indent=2))
        return path

    def load(self, path: str | Path) -> None:
        """Resume from a checkpoint file written by :meth:`save`."""
        self.load_state_dict(load_checkpoint(path, CHECKPOINT_SECTIONS), source=path)

    def _check_fits(self, state: dict[str, Any], source: str | Path, use: str) -> None:
        """Refuse (naming ``source``) a checkpoint of another algorithm or other env shapes;
        ``use`` is what the user tried (``resume``, ``start from it``)."""
        if state.get("algorithm") != self.algorithm.name:
            raise CheckpointError(
                f"checkpoint {source} was written by algorithm {state.get('algorithm')!r}, this "
                f"run uses {self.algorithm.name!r}; {use} with the same algo config"
            )
        if state.get("compat") and self.compat and state["compat"] != self.compat:
            raise CheckpointError(
                f"checkpoint {source} was trained on {state['compat']} but this run has "
                f"{self.compat}; {use} with the same env shapes and option count"
            )

    def warm_start(
        self, state: dict[str, Any], source: str | Path = "<state>", task_state: bool = True
    ) -> None:
        """Start this fresh run from another run's learned weights (``init.checkpoint``: a task
        change, fine-tuning): its model (policy, critic, option heads) and, if ``task_state``,
        what the env takes of its env task state (the running normalisation statistics, a
        curriculum's level; ``load_warm_start_state`` in ``task_hooks``). Nothing else: the run
        keeps its own fresh Adam state, frame and task counters, RNG streams and first stage,
        so it counts from 0 after the change. Clear errors (naming ``source``) if the
        checkpoint does not fit, before any training."""
        if self.frames:
            raise RuntimeError(f"warm_start needs a fresh run, this one is at {self.frames} frames")
        self._check_fits(state, source, "start from it")
        try:
            self.algorithm.model.load_state_dict(state["model"])
        except (RuntimeError, KeyError) as err:
            raise CheckpointError(
                f"checkpoint {source}: its weights do not fit this run's networks ({err}); start "
                "from a checkpoint with the same algo.hidden and option settings"
            ) from err
        if task_state:
            saved = state["env_task_state"]
            owners = task_state_owners(self.env)
            if set(saved) != owners:
                raise CheckpointError(
                    f"checkpoint {source} holds the env task state of {sorted(saved)} but this "
                    f"run's env has task hooks at {sorted(owners)}; start from a run of the same "
                    "env stack, or set init.fresh_task_state=true"
                )
            self._pending = {"warm_start": True, "env_task_state": saved}
            if self.settings.collector_backend in WORKER_BACKENDS:
                worker = {"task_state": saved, "warm_start": True}
                self._pending["collector_workers"] = [worker] * self.settings.collector_workers
        self._apply_stage()
        log.info("started from the weights of %s", source)

    def load_state_dict(self, state: dict[str, Any], source: str | Path = "<state>") -> None:
        """Resume from a loaded checkpoint; clear errors (naming ``source``) if it does not fit."""
        path = source
        self._check_fits(state, path, "resume")
        try:
            self.algorithm.model.load_state_dict(state["model"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.schedule.load_state_dict(state["schedule"])
        except (RuntimeError, ValueError, KeyError) as err:
            raise CheckpointError(
                f"checkpoint {path} does not fit this configuration ({err}); resume with the "
                "config the run was started with"
            ) from err
        counters = state["counters"]
        self.frames, self.episodes = counters["frames"], counters["episodes"]
        self.iteration = counters["iteration"]
        self.stop_reason = state.get("stop_reason")
        self.last_metrics = dict(state.get("metrics") or {})
        self.wall_time = float(counters.get("wall_time", 0.0))
        if "option_health" in state:  # (checkpoints from before the streak was saved: none)
            self.option_health.load_state_dict(state["option_health"])
        self._pending = {"rng": state["rng"], "env_task_state": state["env_task_state"]}
        backend = self.settings.collector_backend
        if backend in WORKER_BACKENDS:
            workers = state.get("collector_workers") or []
            if len(workers) != self.settings.collector_workers:
                raise CheckpointError(
                    f"checkpoint {path} holds the task and RNG state of {len(workers)} collector "
                    f"workers (0: collector.backend=single), this run has "
                    f"collector.backend={backend} with collector.workers="
                    f"{self.settings.collector_workers}; resume with the collector settings the "
                    "run was started with"
                )
            self._pending["collector_workers"] = workers
            self._load_in_flight(state, path)
        elif "collector_workers" in state:
            raise CheckpointError(
                f"checkpoint {path} was written by {len(state['collector_workers'])} collector "
                "workers (collector.backend=multi or ray), this run has collector.backend=single; "
                "resume with the collector settings the run was started with"
            )
        if source != "<state>":
            self.last_checkpoint = (Path(source), self.frames)
        self._apply_stage()
        log.info("resumed %s at %d frames, stage %s", path, self.frames, self.schedule.current.name)
