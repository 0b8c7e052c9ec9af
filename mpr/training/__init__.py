"""Training (``mpr train``): tuples, mining, augmentation, losses, checkpoints and resume."""

from __future__ import annotations

from .interrupt import TrainingInterrupted
from .trainer import Trainer, TrainResult, train

__all__ = ["TrainResult", "Trainer", "TrainingInterrupted", "train"]
