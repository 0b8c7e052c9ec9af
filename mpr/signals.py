"""Signal handling, in one place: SIGINT / SIGTERM become interrupts that clean-up code sees.

- While an MLflow run is open, SIGTERM raises :class:`Terminated` (a ``KeyboardInterrupt``)
  in the main thread, so ``finally`` blocks and context managers end the run KILLED
  (:func:`raise_on_sigterm` / :func:`restore_sigterm`, used by ``mpr.tracking``).
- While training runs, :class:`StopRequests` turns the first SIGINT or SIGTERM into a request
  (the current step finishes and a checkpoint is saved); a second one interrupts at once.

Handlers are installed only in the main thread (elsewhere Python does not allow it) and the
previous ones are always restored.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Any

#: The signals that stop a run.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: The one line the command line prints on stderr when Ctrl-C stops it.
INTERRUPTED = "interrupted"


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when the process receives SIGTERM during a tracked run."""

    signum = int(signal.SIGTERM)


def signal_number(exc: BaseException) -> int:
    """The signal an interrupt came from: its ``signum``, else SIGINT (Ctrl-C)."""
    signum = getattr(exc, "signum", None)
    return int(signum) if isinstance(signum, int) else int(signal.SIGINT)


def exit_code(signum: int) -> int:
    """The shell's exit status for a process stopped by ``signum`` (130 for SIGINT)."""
    return 128 + int(signum)


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise Terminated(f"received signal {signum}")


_SIGTERM: dict[str, Any] = {"previous": None}


def raise_on_sigterm() -> None:
    """From now on SIGTERM raises :class:`Terminated` (idempotent; main thread only)."""
    if not _in_main_thread() or _SIGTERM["previous"] is not None:
        return
    try:
        _SIGTERM["previous"] = signal.signal(signal.SIGTERM, _on_sigterm)
    except (ValueError, OSError):  # not allowed here (embedded interpreters)
        _SIGTERM["previous"] = None


def restore_sigterm() -> None:
    """Put back the SIGTERM handler :func:`raise_on_sigterm` replaced."""
    previous = _SIGTERM["previous"]
    if previous is not None and _in_main_thread():
        signal.signal(signal.SIGTERM, previous)
        _SIGTERM["previous"] = None


class StopRequests:
    """While active, SIGINT and SIGTERM set :attr:`signum` instead of raising; a repeated
    signal raises ``KeyboardInterrupt`` (outside the main thread nothing is installed)."""

    SIGNALS = STOP_SIGNALS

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
        if _in_main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc_info: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()
