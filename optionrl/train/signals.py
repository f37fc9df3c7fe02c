"""Graceful stops: SIGTERM (cluster pre-emption) or SIGINT (Ctrl-C) ends a run at a safe point.

Inside :class:`GracefulStop` the first SIGTERM or SIGINT only records the signal; the training
loop checks :attr:`GracefulStop.signal` after each iteration and ends with a checkpoint. What
follows the first signal:

- the same signal again within :data:`REPEAT_GRACE_S` of the first is the same stop (a key
  bounce, or one signal delivered twice, e.g. to a wrapper script's process group and forwarded
  by it), logged once and otherwise ignored;
- any later SIGTERM or SIGINT stops at once: the handler raises :class:`StopNow` (a
  ``BaseException``, so no ``except Exception`` on the way out swallows it), and what was
  trained since the last checkpoint is lost;
- a signal that would stop at once while a checkpoint is written (inside
  :meth:`GracefulStop.deferred`) waits for the write to complete; :class:`StopNow` is raised
  when the block ends;
- once :class:`StopNow` is raised, further signals are ignored until the handlers are restored.

Handlers are installed only in the main thread (Python allows no other) and restored on exit.
A context that took a stop signal keeps its handlers until the grace period of the first signal
is over before it restores them (at most :data:`REPEAT_GRACE_S` more): a run that stopped within
that time has nothing left to stop, and a repeat arriving then is still the same stop, not the
handler of whatever ran before (a ``KeyboardInterrupt`` as the process exits).
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType, TracebackType

log = logging.getLogger(__name__)

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
#: Seconds after the first stop signal in which a repeat of the same signal is the same stop.
REPEAT_GRACE_S = 0.5


class StopNow(BaseException):
    """A second stop signal: the run stops at once; :attr:`signum` is that signal."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"second stop signal {signal.Signals(signum).name}: stopping at once")


class GracefulStop:
    """Context manager recording the first stop signal in :attr:`signal` (None until then).

    ``lost`` returns what stopping at once would lose now (the first signal's warning says it),
    e.g. ``"the 512 frames since checkpoint runs/a/checkpoints/last.pt (at 256 frames)"``.
    """

    def __init__(self, lost: Callable[[], str] | None = None) -> None:
        self.signal: int | None = None
        #: The signal that stops at once (None until one arrives).
        self.immediate: int | None = None
        self._lost = lost or (lambda: "what was trained since the last checkpoint")
        self._first_at = 0.0
        self._repeat_logged = False
        self._deferring = 0
        self._closing = False
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        now = time.monotonic()
        if self.signal is None:
            self.signal, self._first_at = signum, now
            log.warning(
                "%s received: stopping after this iteration with a checkpoint. A second SIGINT "
                "or SIGTERM (more than %.1f s after this one) stops at once and loses %s",
                name,
                REPEAT_GRACE_S,
                self._lost(),
            )
            return
        if self.immediate is not None:
            return  # already stopping at once
        if self._closing:  # the stopped run has ended: there is nothing left to stop
            log.warning("%s after the run stopped: taken as the same stop", name)
            return
        if signum == self.signal and now - self._first_at < REPEAT_GRACE_S:
            if not self._repeat_logged:
                self._repeat_logged = True
                log.warning(
                    "%s again %.0f ms after the first: taken as the same stop (a key bounce or "
                    "a signal delivered twice); send it again later to stop at once",
                    name,
                    1000 * (now - self._first_at),
                )
            return
        self.immediate = signum
        if self._deferring:
            log.warning(
                "%s received while a checkpoint is written: stopping at once when the write "
                "is complete",
                name,
            )
            return
        raise StopNow(signum)

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """A block (a checkpoint write) that a signal stopping at once does not interrupt: such
        a signal is recorded, and :class:`StopNow` is raised when the block has completed."""
        self._deferring += 1
        try:
            yield
        finally:
            self._deferring -= 1
        if self.immediate is not None and not self._deferring:
            raise StopNow(self.immediate)

    def __enter__(self) -> GracefulStop:
        if threading.current_thread() is threading.main_thread():
            for signum in STOP_SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._previous and self.signal is not None:
            self._closing = True  # (the grace period's repeats are still this stop's)
            time.sleep(max(0.0, self._first_at + REPEAT_GRACE_S - time.monotonic()))
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()
