"""The interrupt a training run ends with after a signal (``mpr.signals`` handles the signals)."""

from __future__ import annotations

import signal
from typing import Any

from ..signals import exit_code


class TrainingInterrupted(KeyboardInterrupt):
    """Training stopped by a signal after saving a checkpoint; ``exit_code`` is 128 + signal
    (130 for SIGINT, 143 for SIGTERM)."""

    def __init__(self, signum: int, checkpoint: str | None = None) -> None:
        self.signum = int(signum)
        self.checkpoint = checkpoint
        name = signal.Signals(self.signum).name
        where = f"; checkpoint {checkpoint}" if checkpoint else ""
        super().__init__(f"training interrupted by {name}{where}")

    def __reduce__(self) -> tuple[Any, tuple[int, str | None]]:
        return type(self), (self.signum, self.checkpoint)

    @property
    def exit_code(self) -> int:
        return exit_code(self.signum)
