"""Graceful stop on SIGINT / SIGTERM: the first signal lets the current step finish, a second
one abandons it at once."""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Any


class TrainingInterrupted(KeyboardInterrupt):
    """Training stopped by a signal after saving a checkpoint; ``exit_code`` is 128 + signal
    (130 for SIGINT, 143 for SIGTERM)."""

    def __init__(self, signum: int, checkpoint: str | None = None) -> None:
        self.signum = int(signum)
        self.checkpoint = checkpoint
        name = signal.Signals(self.signum).name
        where = f"; checkpoint {checkpoint}" if checkpoint else ""
        super().__init__(f"training interrupted by {name}{where}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class StopRequests:
    """While active, SIGINT and SIGTERM set :attr:`signum` instead of raising; a repeated
    signal raises ``KeyboardInterrupt`` (outside the main thread nothing is installed)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt(f"second {signal.Signals(signum).name}: stopping now")
        self.signum = signum

    def __enter__(self) -> StopRequests:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc_info: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()
