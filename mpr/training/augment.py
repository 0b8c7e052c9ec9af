"""Query augmentation during training: one yaw rotation for every sensor, and translation.

The rotation angle is shared by all sensors, so the sensors stay aligned: it is a random
multiple of the coarsest step every sensor's ``Representation.rotation_step`` divides
(LiDAR 2pi/900 and radar 2pi/225 give multiples of 2pi/225). Sensors with a step are rotated
on the image (``rotate_image``); the others are rendered from the rotated raw data
(``render_rotated``). Translation moves the raw data (``mpr.frames.translate_sensor_data``)
and renders it again.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np
import torch

from ..components import Representation
from ..errors import TrainingError
from ..frames import Frame, SensorData, translate_sensor_data
from ..settings import AugmentSettings

TURN = 2.0 * math.pi


def columns_per_turn(sensor: str, step: float) -> int:
    """How many steps make a full turn; the step must divide 2pi."""
    n = TURN / step
    if step <= 0 or abs(n - round(n)) > 1e-6 * max(n, 1.0):
        raise TrainingError(
            f"sensor '{sensor}': rotation_step {step!r} rad does not divide a full turn "
            f"(2pi / step = {n:.6f}); angle-consistent rotation needs 2pi / N"
        )
    return int(round(n))


def common_rotation_step(steps: Mapping[str, float | None]) -> float | None:
    """The coarsest angle every given step divides (2pi / gcd of the columns per turn);
    None when no sensor has a step (any angle can be rendered then)."""
    counts = [columns_per_turn(s, v) for s, v in steps.items() if v is not None]
    if not counts:
        return None
    return TURN / math.gcd(*counts)


class QueryAugmenter:
    """Rotates and translates training queries; draws from the generator it is given."""

    def __init__(
        self,
        sources: Mapping[str, str],
        representations: Mapping[str, Representation],
        settings: AugmentSettings,
        load_frame: Callable[[str], Frame],
    ) -> None:
        self.sources = dict(sources)
        self.representations = dict(representations)
        self.rotation = bool(settings.rotation)
        self.translation = float(settings.translation)
        if self.translation < 0:
            raise TrainingError(
                f"train.augment.translation must be >= 0 metres, got {self.translation}"
            )
        self.load_frame = load_frame
        self.steps = {s: rep.rotation_step for s, rep in self.representations.items()}
        self.step = common_rotation_step(self.steps) if self.rotation else None
        self.turns = 0 if self.step is None else int(round(TURN / self.step))

    @property
    def active(self) -> bool:
        return self.rotation or self.translation > 0

    def draw(self, rng: np.random.Generator) -> tuple[float, float, float]:
        """(angle, dx, dy) for one query."""
        angle = 0.0
        if self.rotation:
            angle = self.step * int(rng.integers(self.turns)) if self.step else rng.random() * TURN
        dx = dy = 0.0
        if self.translation > 0:
            dx, dy = (float(v) for v in rng.uniform(-self.translation, self.translation, 2))
        return angle, dx, dy

    def __call__(
        self, frame_id: str, images: Mapping[str, torch.Tensor], rng: np.random.Generator
    ) -> dict[str, torch.Tensor]:
        """The query's {sensor: C x H x W} images, augmented."""
        angle, dx, dy = self.draw(rng)
        return self.apply(frame_id, images, angle, dx, dy)

    def apply(
        self,
        frame_id: str,
        images: Mapping[str, torch.Tensor],
        angle: float,
        dx: float = 0.0,
        dy: float = 0.0,
    ) -> dict[str, torch.Tensor]:
        """``images`` as seen by the sensors turned by ``angle`` and moved by (dx, dy)."""
        moved = dx != 0.0 or dy != 0.0
        raw_needed = moved or (angle != 0.0 and any(v is None for v in self.steps.values()))
        frame = self.load_frame(frame_id) if raw_needed else None
        out: dict[str, torch.Tensor] = {}
        for sensor, rep in self.representations.items():
            image = images[sensor]
            if frame is not None and (moved or self.steps[sensor] is None):
                data = self._raw(frame, sensor)
                if moved:
                    try:
                        data = translate_sensor_data(data, dx, dy)
                    except TypeError as exc:
                        raise TrainingError(
                            f"train.augment.translation: sensor '{sensor}' cannot be "
                            f"translated ({exc}); set train.augment.translation=0"
                        ) from None
                if self.steps[sensor] is None:
                    rendered = rep.render_rotated(data, angle) if angle else rep.render(data)
                    out[sensor] = torch.from_numpy(np.ascontiguousarray(rendered, np.float32))
                    continue
                image = torch.from_numpy(np.ascontiguousarray(rep.render(data), np.float32))
            out[sensor] = rep.rotate_image(image, angle) if angle else image
        return out

    def _raw(self, frame: Frame, sensor: str) -> SensorData:
        source = self.sources.get(sensor, sensor)
        if source not in frame.sensors:
            raise TrainingError(
                f"frame '{frame.id}' has no sensor '{source}' (recipe sensor '{sensor}'); it "
                f"has: {', '.join(frame.sensors) or 'none'}"
            )
        return frame.sensors[source]
