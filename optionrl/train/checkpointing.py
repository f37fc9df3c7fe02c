"""What a run's checkpoint holds, and how a run continues from one: resume, warm start, and the
message of a run that ended without its last progress saved.

:class:`Checkpointing` is the part of :class:`~optionrl.train.trainer.Trainer` that reads and
writes its state (:meth:`~Checkpointing.state_dict`, :meth:`~Checkpointing.save`,
:meth:`~Checkpointing.load`, :meth:`~Checkpointing.warm_start`); the file format itself (atomic
writes, the allowlisted unpickler, migration) is :mod:`optionrl.train.checkpoint`'s.

A resume restores model, optimiser, stage schedule, counters, RNG states, the option-health
streak, the env task state (:mod:`optionrl.train.task_hooks`; every worker's with
``collector.backend=multi`` or ``ray``), an overlapped run's batch in flight and the logger. The
RNG and env state reach the collector when it is built (:class:`~.collection.Collection`'s
``pending``), since building it resets the envs.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

from optionrl.train.checkpoint import (
    CheckpointError,
    load_checkpoint,
    rng_state,
    save_checkpoint,
)
from optionrl.train.task_hooks import task_state_owners

if TYPE_CHECKING:
    from optionrl.train.trainer import Trainer

log = logging.getLogger(__name__)

#: The sections a resume needs (:meth:`Checkpointing.load` refuses a checkpoint without one).
CHECKPOINT_SECTIONS = ("model", "optimizer", "schedule", "counters", "rng", "env_task_state")
#: The checkpoint section of an overlapped run (``collector.overlap=true``): the weights and the
#: stage index the batch after the checkpoint is (or would be) dispatched with.
OVERLAP_SECTION = "collector_overlap"
#: What :meth:`Checkpointing.warm_start` reads of another run's checkpoint.
WARM_START_SECTIONS = ("model", "compat", "algorithm", "env_task_state")


class RunAborted(RuntimeError):
    """The run ended before its end (a second stop signal, a non-finite observation, a dead
    collector worker) without a checkpoint of its last progress. The message is one paragraph:
    what happened, what is lost, where the last good checkpoint is and how to continue;
    :attr:`exit_code` is the app's (``128 + signum`` after a signal, else 1)."""

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class Checkpointing:
    """The checkpoint side of :class:`~optionrl.train.trainer.Trainer` (a mixin: it reads and
    sets the trainer's counters, networks, optimiser, schedule and :attr:`collection`)."""

    #: This run's last good checkpoint and the frames it holds: the last one written, or the
    #: one the run resumed from (None before either).
    last_checkpoint: tuple[Path, int] | None = None

    # ------------------------------------------------------------------ writing
    def state_dict(self: Trainer) -> dict[str, Any]:
        workers = self.collection.worker_states()
        extra = {} if workers is None else {"collector_workers": workers}
        if self.settings.collector_overlap:
            extra[OVERLAP_SECTION] = self.collection.in_flight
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
            "env_task_state": self.collection.env_task_state(workers),
            **extra,
            "logger": self.logger.state_dict() if hasattr(self.logger, "state_dict") else None,
            "config": self.config,
            "overrides": self.overrides,
            "compat": self.compat,
            "algorithm": self.algorithm.name,
            "stop_reason": self.stop_reason,
            "metrics": self.last_metrics,
        }

    def save(self: Trainer) -> Path:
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

    # ------------------------------------------------------------------ reading
    def load(self: Trainer, path: str | Path) -> None:
        """Resume from a checkpoint file written by :meth:`save`."""
        self.load_state_dict(load_checkpoint(path, CHECKPOINT_SECTIONS), source=path)

    def load_state_dict(
        self: Trainer, state: dict[str, Any], source: str | Path = "<state>"
    ) -> None:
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
        pending = {"rng": state["rng"], "env_task_state": state["env_task_state"]}
        backend = self.settings.collector_backend
        if self.collection.on_workers:
            workers = state.get("collector_workers") or []
            if len(workers) != self.settings.collector_workers:
                raise CheckpointError(
                    f"checkpoint {path} holds the task and RNG state of {len(workers)} collector "
                    f"workers (0: collector.backend=single), this run has "
                    f"collector.backend={backend} with collector.workers="
                    f"{self.settings.collector_workers}; resume with the collector settings the "
                    "run was started with"
                )
            pending["collector_workers"] = workers
            self._load_in_flight(state, path)
        elif "collector_workers" in state:
            raise CheckpointError(
                f"checkpoint {path} was written by {len(state['collector_workers'])} collector "
                "workers (collector.backend=multi or ray), this run has collector.backend=single; "
                "resume with the collector settings the run was started with"
            )
        self.collection.pending = pending
        if source != "<state>":
            self.last_checkpoint = (Path(source), self.frames)
        self._apply_stage()
        log.info("resumed %s at %d frames, stage %s", path, self.frames, self.schedule.current.name)

    def warm_start(
        self: Trainer,
        state: dict[str, Any],
        source: str | Path = "<state>",
        task_state: bool = True,
    ) -> None:
        """Start this fresh run from another run's learned weights (``init.checkpoint``: a task
        change, fine-tuning): its model (policy, critic, option heads) and, if ``task_state``,
        what the env takes of its env task state (the running normalisation statistics, a
        curriculum's level; ``load_warm_start_state`` in ``task_hooks``). Nothing else: the run
        keeps its own fresh optimiser state, frame and task counters, RNG streams and first stage,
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
            pending: dict[str, Any] = {"warm_start": True, "env_task_state": saved}
            if self.collection.on_workers:
                worker = {"task_state": saved, "warm_start": True}
                pending["collector_workers"] = [worker] * self.settings.collector_workers
            self.collection.pending = pending
        self._apply_stage()
        log.info("started from the weights of %s", source)

    def _check_fits(self: Trainer, state: dict[str, Any], source: str | Path, use: str) -> None:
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

    def _load_in_flight(self: Trainer, state: dict[str, Any], path: str | Path) -> None:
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
        self.collection.in_flight = state.get(OVERLAP_SECTION)

    # ------------------------------------------------------------------ an early end
    def lost_by_stopping_now(self: Trainer) -> str:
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

    def aborted(self: Trainer, what: str) -> str:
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
