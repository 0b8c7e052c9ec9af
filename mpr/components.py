"""Base classes of the component kinds that are not plain ``torch.nn.Module`` subclasses.

Encoders, fusers, aggregators and losses are ``torch.nn.Module`` subclasses following the
contracts in ``docs/architecture.md``; representations, datasets, augmentations, synthesizers
and converters derive from the classes here.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import DatasetError, MprError
from .frames import Frame, PointCloud, PolarScan, SensorData, rotate_sensor_data

if TYPE_CHECKING:  # pragma: no cover
    import torch

    from .data.split import Split


class Representation(abc.ABC):
    """Turns one sensor's data into a C x H x W float32 image."""

    #: The sensor data types this representation renders.
    accepts: tuple[type, ...] = (PointCloud, PolarScan)

    @property
    @abc.abstractmethod
    def output_shape(self) -> tuple[int, int, int]:
        """(channels, height, width) of every rendered image."""

    @abc.abstractmethod
    def render(self, data: SensorData) -> np.ndarray:
        """Render one sensor entry."""

    @property
    def rotation_step(self) -> float | None:
        """Radians per column when a yaw rotation is a circular column shift, else None."""
        return None

    def rotate_image(self, image: torch.Tensor, angle: float) -> torch.Tensor:
        """The image of the same data seen by a sensor turned by ``angle`` radians."""
        raise NotImplementedError(f"{type(self).__name__} has no image rotation action")

    def render_rotated(self, data: SensorData, angle: float) -> np.ndarray:
        """Render ``data`` as seen by a sensor turned by ``angle`` (honest for any grid)."""
        return self.render(rotate_sensor_data(data, angle))

    def settings_key(self) -> dict[str, Any]:
        """Everything that changes the rendered output (used in cache keys)."""
        return {k: v for k, v in vars(self).items() if not k.startswith("_")}


def roll_columns(image: Any, angle: float, columns: int, what: str) -> Any:
    """``image`` (numpy or torch, ... x W) seen by a sensor turned by ``angle`` radians
    counter-clockwise, for a representation whose ``columns`` cover the full circle clockwise:
    the last axis rolls right by ``angle / (2 pi / columns)`` columns, which must be whole
    (``what`` names the representation in the error)."""
    steps = angle * columns / (2.0 * math.pi)
    k = round(steps)
    if abs(steps - k) > 1e-6 * max(1.0, abs(steps)):
        raise MprError(
            f"{what} ({columns} columns) rotates by whole columns only: {angle!r} rad is "
            f"{steps:.6g} columns; use a multiple of 2*pi/{columns} = "
            f"{2.0 * math.pi / columns:.9g} rad"
        )
    k %= columns
    if isinstance(image, np.ndarray):
        return np.roll(image, k, axis=-1)
    import torch

    return torch.roll(image, shifts=k, dims=-1)


@dataclass(frozen=True)
class Skipped:
    """A frame or file a dataset left out, and why."""

    item: str
    reason: str


class Dataset(abc.ABC):
    """Reads one dataset's files as distributed and yields frames."""

    @abc.abstractmethod
    def check(self) -> None:
        """Raise ``DatasetError`` (with the expected layout) if the root is unusable."""

    @property
    @abc.abstractmethod
    def sensors(self) -> dict[str, str]:
        """Sensor name -> "points" | "polar_scan"."""

    @abc.abstractmethod
    def split(self) -> Split:
        """The split of this dataset's configured protocol."""

    @abc.abstractmethod
    def load(self, frame_id: str) -> Frame:
        """Read one frame with all its sensors."""

    @property
    def skipped(self) -> list[Skipped]:
        """Frames or files left out so far (``on_error: skip``, missing sync, ...)."""
        return []


class SkippingDataset(Dataset):
    """A dataset with an ``on_error`` setting: ``raise`` on a bad file, or ``skip`` it and list
    it in ``skipped`` (the subclass validates the value before calling ``__init__``)."""

    def __init__(self, on_error: str) -> None:
        self.on_error = on_error
        self._skipped: list[Skipped] = []

    @property
    def skipped(self) -> list[Skipped]:
        return list(self._skipped)

    def _skip(self, item: str | Path, reason: str) -> None:
        """List ``item`` as left out, whatever ``on_error`` says."""
        self._skipped.append(Skipped(str(item), reason))

    def _fail(self, path: str | Path, problem: str) -> None:
        """Raise ``DatasetError(path, problem)`` under ``on_error: raise``, else list it."""
        if self.on_error == "raise":
            raise DatasetError(path, problem)
        self._skip(path, problem)

    @contextmanager
    def _listing_failures(self, item: str | Path | None = None) -> Iterator[None]:
        """Let a ``DatasetError`` in the block propagate; under ``on_error: skip`` first list
        it (under ``item``, or the error's path)."""
        try:
            yield
        except DatasetError as exc:
            if self.on_error == "skip":
                self._skip(exc.path if item is None else item, exc.problem)
            raise


class Augmentation(abc.ABC):
    """Changes a frame's raw sensor data (weather, jitter); never mutates its input."""

    @abc.abstractmethod
    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        """The augmented copy of ``frame``."""


ProgressCallback = Callable[[int, int], None]
"""Called with (done, total) as long work advances."""


class Synthesizer(abc.ABC):
    """Generates a dataset on disk in a real dataset format."""

    presets: tuple[str, ...] = ()
    formats: tuple[str, ...] = ()

    @abc.abstractmethod
    def generate(
        self,
        out: Path,
        preset: str,
        seed: int,
        format: str,
        progress: ProgressCallback | None = None,
    ) -> Path:
        """Write the dataset under ``out`` and return its root."""

    def is_complete(self, out: Path) -> bool:
        """Does ``out`` already hold a finished dataset of this synthesizer? (Default: no.)"""
        return False

    def describe(self, out: Path) -> dict[str, str]:
        """What the dataset under ``out`` (a root ``generate`` returned) holds: part name ->
        one-line description (``mpr data synth`` prints them). Default: nothing."""
        return {}


class Converter(abc.ABC):
    """Turns a foreign checkpoint into an mpr checkpoint."""

    @abc.abstractmethod
    def convert(self, src: Path, out: Path, recipe: dict[str, Any] | None = None) -> Path:
        """Read ``src`` and write an mpr checkpoint to ``out`` (for ``recipe``'s model, or the
        converter's own architecture when None)."""
