"""Graceful stops: SIGTERM (cluster pre-emption) or SIGINT (Ctrl-C) ends a run at a safe point.

Inside :class:`GracefulStop` the first SIGTERM or SIGINT only records the signal; the training
loop checks :attr:`GracefulStop.signal` after each iteration and ends with a checkpoint. A second
signal stops at once (``KeyboardInterrupt``), for a run that must not wait for its iteration.
Handlers are installed only in the main thread (Python allows no other) and restored on exit.
"""

from __future__ import annotations

import logging
import signal
import threading
from types import FrameType, TracebackType

log = logging.getLogger(__name__)

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class GracefulStop:
    """Context manager recording the first stop signal in :attr:`signal` (None until then)."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signal is not None:
            raise KeyboardInterrupt(f"second {signal.Signals(signum).name}: stopping now")
        self.signal = signum
        log.warning(
            "%s received: stopping after this iteration with a checkpoint (send it again to "
            "stop at once, losing the iteration)",
            signal.Signals(signum).name,
        )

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
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()
