"""The ``mpr`` console script (and ``python -m mpr``): Ctrl-C exits 130 with one line, even
while the command line (Typer, torch, MLflow, ...) is still importing.

This module imports only a few standard-library modules and :mod:`mpr.signals`, so the handler
is in place before any heavy import starts.
"""

from __future__ import annotations

import os
import signal
import sys
from types import FrameType
from typing import Any

from .signals import INTERRUPTED, exit_code, signal_number


def _color(stream: Any) -> bool:
    """Whether ``stream`` takes colour, as rich decides for the CLI's own message."""
    if os.environ.get("NO_COLOR") or os.environ.get("TERM") == "dumb":
        return False
    if os.environ.get("FORCE_COLOR"):
        return True
    isatty = getattr(stream, "isatty", None)
    return bool(isatty is not None and isatty())


def report_interrupt() -> None:
    """Print the CLI's interrupt line on stderr (bold red on a terminal)."""
    stream = sys.stderr
    if stream is None:  # pythonw, or stderr closed
        return
    line = f"\x1b[1;31m{INTERRUPTED}\x1b[0m" if _color(stream) else INTERRUPTED
    try:
        stream.write(line + "\n")
        stream.flush()
    except (OSError, ValueError):  # a closed or broken stderr: the exit status still tells
        pass


def _exit_now(signum: int, frame: FrameType | None) -> None:
    """SIGINT while importing: one line and exit at once (nothing has been done to clean up)."""
    report_interrupt()
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(exit_code(signum))


def _install(handler: Any) -> Any:
    """Make ``handler`` the SIGINT handler and return the previous one; ``None`` where
    nothing was installed (SIGINT ignored, as for a background job, or not the main thread)."""
    try:
        previous = signal.getsignal(signal.SIGINT)
        if previous is signal.SIG_IGN or previous is None:  # ignored, or not set from Python
            return None
        signal.signal(signal.SIGINT, handler)
    except (ValueError, OSError):  # not the main thread, or an embedding interpreter
        return None
    return previous


def _silent_interrupt(exc: SystemExit) -> bool:
    """Whether ``exc`` is Typer's exit for a Ctrl-C that nothing reported: ``Exit(130)``
    raised from the ``KeyboardInterrupt`` (a command's own handler prints the line itself)."""
    cause = exc.__context__
    return (
        exc.code == exit_code(signal.SIGINT)
        and getattr(cause, "exit_code", None) == exc.code
        and isinstance(getattr(cause, "__cause__", None), KeyboardInterrupt)
    )


def _finish_interrupted() -> None:
    """Report an interrupt; a second Ctrl-C while the process exits ends it at once."""
    _install(signal.SIG_DFL)
    report_interrupt()


def main() -> None:
    """Import the command line with Ctrl-C handled, then run it."""
    previous = _install(_exit_now)
    try:
        from .cli import main as cli_main
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    try:
        cli_main()
    except KeyboardInterrupt as exc:  # outside any command (while Typer starts up)
        _finish_interrupted()
        sys.exit(exit_code(signal_number(exc)))
    except SystemExit as exc:
        if _silent_interrupt(exc):
            _finish_interrupted()
        raise
