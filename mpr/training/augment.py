"""Query augmentation during training: one yaw rotation for every sensor, translation, and
weather (augmentations from the registry, applied to the raw frame).

The rotation angle is shared by all sensors, so the sensors stay aligned: it is a random
multiple of the coarsest step every sensor's ``Representation.rotation_step`` divides
(LiDAR 2pi/900 and radar 2pi/225 give multiples of 2pi/225), or any angle when no sensor has a
step. Translation is uniform in [-t, t] metres on x and y. With ``weather`` configured, a
query gets one of the weather augmentations (uniformly) with ``weather_probability``. The drawn
view is rendered by ``mpr.views`` (column shifts where possible, re-rendering from raw data
otherwise). Without weather the draws are exactly those of a run without the setting.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
import torch

from ..components import Augmentation
from ..errors import TrainingError
from ..frames import Frame
from ..settings import AugmentSettings
from ..views import TURN, Renderer, UntranslatableSensor, View


class QueryAugmenter:
    """Rotates and translates training queries; draws from the generator it is given."""

    def __init__(
        self,
        renderer: Renderer,
        settings: AugmentSettings,
        load_frame: Callable[[str], Frame],
        weather: Sequence[Augmentation] = (),
    ) -> None:
        """``weather``: the built ``settings.weather`` augmentations (the trainer builds them
        from the augmentation registry)."""
        self.renderer = renderer
        self.rotation = bool(settings.rotation)
        self.translation = float(settings.translation)
        if self.translation < 0:
            raise TrainingError(
                f"train.augment.translation must be >= 0 metres, got {self.translation}"
            )
        self.weather = tuple(weather)
        self.weather_probability = float(settings.weather_probability)
        if not 0.0 <= self.weather_probability <= 1.0:
            raise TrainingError(
                "train.augment.weather_probability must be in [0, 1], got "
                f"{self.weather_probability}"
            )
        self.load_frame = load_frame
        self.step = renderer.rotation_step if self.rotation else None
        self.turns = 0 if self.step is None else int(round(TURN / self.step))

    @property
    def active(self) -> bool:
        return self.rotation or self.translation > 0 or bool(self.weather)

    def draw(self, rng: np.random.Generator) -> tuple[float, float, float]:
        """(angle, dx, dy) for one query."""
        angle = 0.0
        if self.rotation:
            angle = self.step * int(rng.integers(self.turns)) if self.step else rng.random() * TURN
        dx = dy = 0.0
        if self.translation > 0:
            dx, dy = (float(v) for v in rng.uniform(-self.translation, self.translation, 2))
        return angle, dx, dy

    def draw_weather(self, rng: np.random.Generator) -> Augmentation | None:
        """The weather of one query, or None (no draw at all without weather)."""
        if not self.weather:
            return None
        hit = rng.random() < self.weather_probability
        which = int(rng.integers(len(self.weather)))
        return self.weather[which] if hit else None

    def __call__(
        self, frame_id: str, images: Mapping[str, torch.Tensor], rng: np.random.Generator
    ) -> dict[str, torch.Tensor]:
        """The query's {sensor: C x H x W} images, augmented."""
        angle, dx, dy = self.draw(rng)
        weather = self.draw_weather(rng)
        return self.apply(frame_id, images, angle, dx, dy, weather, rng)

    def apply(
        self,
        frame_id: str,
        images: Mapping[str, torch.Tensor],
        angle: float,
        dx: float = 0.0,
        dy: float = 0.0,
        weather: Augmentation | None = None,
        rng: np.random.Generator | None = None,
    ) -> dict[str, torch.Tensor]:
        """``images`` as seen by the sensors turned by ``angle`` and moved by (dx, dy), under
        ``weather`` (drawing from ``rng``)."""
        view = View(angle, dx, dy, () if weather is None else (weather,))
        frame = self.load_frame(frame_id) if self.renderer.needs_frame(view) else None
        plain = {s: image.numpy() for s, image in images.items()}
        try:
            out = self.renderer.render_view(frame, view, plain, rng)
        except UntranslatableSensor as exc:
            raise TrainingError(
                f"train.augment.translation: {exc}; set train.augment.translation=0"
            ) from None
        return {s: torch.from_numpy(image) for s, image in out.items()}
