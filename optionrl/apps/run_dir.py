"""One run per ``run_dir``, and the run goes where ``run_dir`` says.

:class:`RunDirLock` holds ``<run_dir>/.optionrl.lock`` (an exclusive ``flock``, which the kernel
drops when the process dies) for as long as a run writes there; the file names its owner
(PID, host, start time, command). A second ``optionrl-train`` on a live run_dir, a second
process of a sweep whose jobs collide, or a Python caller of :func:`optionrl.apps.train.run`
gets :class:`RunDirInUseError` naming that owner, before it writes anything. A lock left by a
killed run is free (its owner's ``flock`` is gone) and is taken over with a note naming the dead
owner.

:class:`RunDirCallback` (``hydra.callbacks.run_dir`` in ``conf/train.yaml``) runs before Hydra
creates the run's directory and writes ``.hydra/`` and ``train.log`` into it: it refuses a
``hydra.run.dir`` / ``hydra.sweep.dir`` that disagrees with ``run_dir`` and a ``run_dir`` that
is a file or not writable, and takes a single run's lock, so a refused run touches nothing of
the live one. A sweep's jobs take theirs in :func:`~optionrl.apps.train.run`; their folders are
named after what the sweep varies (:mod:`optionrl.apps.sweep`).
"""

from __future__ import annotations

import atexit
import datetime
import fcntl
import json
import logging
import os
import socket
import sys
from pathlib import Path
from typing import Any, ClassVar

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from optionrl.apps.checks import ensure_writable_dir
from optionrl.apps.schema import ConfigError
from optionrl.apps.sweep import exclude_unswept_keys

log = logging.getLogger(__name__)

LOCK_NAME = ".optionrl.lock"


class RunDirInUseError(ConfigError):
    """Another live process holds the run_dir's lock; the message names it."""


def _owner_text(owner: dict[str, Any]) -> str:
    if not owner:
        return "a process that left no record"
    return (
        f"PID {owner.get('pid')} on host {owner.get('host')} (started {owner.get('started')}: "
        f"{owner.get('command')})"
    )


class RunDirLock:
    """The exclusive lock of one run directory, re-entrant within this process."""

    #: this process's held locks by resolved run directory
    _held: ClassVar[dict[Path, RunDirLock]] = {}

    def __init__(self, run_dir: Path, fd: int) -> None:
        self.run_dir = run_dir
        self._fd = fd
        self._depth = 0

    @classmethod
    def acquire(cls, run_dir: str | Path) -> RunDirLock:
        """Hold ``run_dir``'s lock (the directory must exist), or raise
        :class:`RunDirInUseError` naming its live owner. Released by :meth:`release` as often
        as acquired, and at the latest when the process exits."""
        run_dir = Path(run_dir).resolve()
        lock = cls._held.get(run_dir)
        if lock is None:
            lock = cls(run_dir, cls._lock_file(run_dir))
            cls._held[run_dir] = lock
            atexit.register(lock._close)
        lock._depth += 1
        return lock

    @staticmethod
    def _read(fd: int) -> dict[str, Any]:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 65536).decode(errors="replace")
        try:
            owner = json.loads(text) if text.strip() else {}
        except json.JSONDecodeError:
            owner = {"pid": "?", "host": "?", "started": "?", "command": text[:200]}
        return owner if isinstance(owner, dict) else {}

    @classmethod
    def _lock_file(cls, run_dir: Path) -> int:
        path = run_dir / LOCK_NAME
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = cls._read(fd)
            os.close(fd)
            raise RunDirInUseError(
                f"run_dir={run_dir} is in use by another optionrl run: {_owner_text(owner)}. Two "
                "runs in one directory would interleave their logs and overwrite each other's "
                "checkpoints, so this one stopped before writing anything. Wait for that run to "
                "end (or stop it), or choose another run_dir."
            ) from None
        previous = cls._read(fd)
        if previous:
            log.warning(
                "run_dir=%s: took over the lock of %s, which no longer holds it (a run that was "
                "killed)",
                run_dir,
                _owner_text(previous),
            )
        record = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "command": " ".join(sys.argv),
        }
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, json.dumps(record).encode())
        os.fsync(fd)
        return fd

    def release(self) -> None:
        """Undo one :meth:`acquire`; the last one frees the directory."""
        self._depth -= 1
        if self._depth <= 0:
            self._close()

    def _close(self) -> None:
        if self._fd < 0:
            return
        # emptied, not removed: a process that opened the file just now must lock the same file
        # a third one would create
        os.ftruncate(self._fd, 0)
        os.close(self._fd)
        self._fd = -1
        self._held.pop(self.run_dir, None)

    def __enter__(self) -> RunDirLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def check_hydra_dir(run_dir: str, hydra_dir: str, hydra_key: str) -> None:
    """``hydra.run.dir`` (or ``hydra.sweep.dir``) must be ``run_dir``: optionrl writes
    everything under ``run_dir`` and records it in the checkpoint."""
    if Path(hydra_dir).resolve() != Path(run_dir).resolve():
        raise ConfigError(
            f"{hydra_key}={hydra_dir} disagrees with run_dir={run_dir}: optionrl writes the whole "
            f"run (checkpoints, logs, Hydra's .hydra/ and train.log) under run_dir and records "
            f"it in the checkpoint. Set run_dir={hydra_dir} instead of {hydra_key}."
        )


def check_fresh_run_dir(run_dir: Path, resume: str | None) -> None:
    """A fresh run (no ``resume=``) may not start in a run_dir that holds another run's
    checkpoint: it would overwrite it."""
    last = run_dir / "checkpoints" / "last.pt"
    if not resume and last.is_file():
        raise ConfigError(
            f"run_dir={run_dir} already holds a run ({last}); a fresh run there would overwrite "
            "its checkpoint. Continue it with resume=auto, or choose another run_dir."
        )


class RunDirCallback(Callback):
    """Hydra callback: the run_dir checks, (single runs) the lock and (sweeps) the job folder
    names, before Hydra writes."""

    def __init__(self) -> None:
        self._lock: RunDirLock | None = None

    @staticmethod
    def _refuse(err: ConfigError) -> None:
        print(f"optionrl-train: {err}", file=sys.stderr)
        sys.exit(1)

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:
            check_hydra_dir(str(config.run_dir), str(config.hydra.run.dir), "hydra.run.dir")
            run_dir = ensure_writable_dir(str(config.run_dir), "run_dir")
            self._lock = RunDirLock.acquire(run_dir)
        except ConfigError as err:
            self._refuse(err)

    def on_run_end(self, config: DictConfig, **kwargs: Any) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:
            check_hydra_dir(str(config.run_dir), str(config.hydra.sweep.dir), "hydra.sweep.dir")
            ensure_writable_dir(str(config.run_dir), "run_dir")
            exclude_unswept_keys(config)
        except ConfigError as err:
            self._refuse(err)
