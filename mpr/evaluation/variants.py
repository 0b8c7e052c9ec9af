"""Query variants of an evaluation: clear, rotated by a yaw angle, or under a weather model.

Only the queries change; the database stays clear and unrotated.

Rotation goes through each representation's own action: a sensor whose representation has a
``rotation_step`` is rotated on the image (``rotate_image``, a column shift for a polar BEV);
any other is rendered again from the rotated raw data (``render_rotated``). All sensors of a
query turn by the same angle, so the angle must be a whole number of columns for every polar
sensor; one that is not is rounded to the nearest common step, and the report says so.

Weather models are augmentations (``registries.augmentations``) applied to the raw frame with
a generator seeded from the recipe seed and the frame id, so results do not depend on batching.
"""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..components import Augmentation, Representation
from ..errors import MprError, RecipeError
from ..frames import Frame

TURN = 2.0 * math.pi


@dataclass
class QueryVariant:
    """How the queries of one result row are changed."""

    key: str = ""  # metric-name part: "" (clear), "rot60", "fog_visibility_50", ...
    label: str = "clear"  # table row label
    angle: float = 0.0  # radians, counter-clockwise
    augmentations: list[dict[str, Any]] = field(default_factory=list)

    @property
    def clear(self) -> bool:
        return self.angle == 0.0 and not self.augmentations


def _scalar(text: str) -> Any:
    from ..recipe import safe_load

    try:
        return safe_load(text)
    except Exception:
        return text


def parse_weather(spec: str) -> dict[str, Any]:
    """``"fog:visibility=50,seed=1"`` -> ``{"name": "fog", "visibility": 50, "seed": 1}``.

    Values are read as YAML scalars (numbers, booleans, lists like ``[lidar]``).
    """
    text = spec.strip()
    name, _, rest = text.partition(":")
    name = name.strip()
    if not name:
        raise RecipeError(
            f"--weather {spec!r}: expected NAME or NAME:key=value,key=value (e.g. "
            "fog:visibility=50)"
        )
    config: dict[str, Any] = {"name": name}
    # split on commas that are not inside brackets (lists such as sensors=[lidar,radar])
    for part in re.split(r",(?![^\[]*\])", rest) if rest.strip() else []:
        key, eq, value = part.partition("=")
        if not eq or not key.strip():
            raise RecipeError(
                f"--weather {spec!r}: '{part}' is not key=value (e.g. fog:visibility=50)"
            )
        config[key.strip()] = _scalar(value.strip())
    return config


def variant_key(config: Mapping[str, Any]) -> str:
    """A metric-name part for an augmentation config: ``fog_visibility_50``."""
    parts = [str(config["name"])] + [f"{k}_{v}" for k, v in config.items() if k != "name"]
    return re.sub(r"[^A-Za-z0-9_]+", "_", "_".join(parts)).strip("_")


def weather_variant(config: Mapping[str, Any]) -> QueryVariant:
    settings = ", ".join(f"{k}={v}" for k, v in config.items() if k != "name")
    label = f"{config['name']}" + (f" ({settings})" if settings else "")
    return QueryVariant(key=variant_key(config), label=label, augmentations=[dict(config)])


def common_step(representations: Mapping[str, Representation]) -> float | None:
    """The coarsest angle every sensor's ``rotation_step`` divides (2pi / gcd of the columns
    per turn); None when no sensor rotates on the image."""
    counts: list[int] = []
    for sensor, rep in representations.items():
        step = rep.rotation_step
        if step is None:
            continue
        n = TURN / step if step > 0 else float("nan")
        if not math.isfinite(n) or abs(n - round(n)) > 1e-6 * max(n, 1.0):
            raise MprError(
                f"sensor '{sensor}': rotation_step {step!r} rad does not divide a full turn; "
                "an angle-consistent rotation needs 2pi / N"
            )
        counts.append(int(round(n)))
    return TURN / math.gcd(*counts) if counts else None


def rotation_variant(
    degrees: float, representations: Mapping[str, Representation]
) -> tuple[QueryVariant, str | None]:
    """The variant for a requested angle and, when it had to be rounded, a note saying so."""
    wanted = math.radians(float(degrees))
    step = common_step(representations)
    if step is None:
        angle = wanted
    else:  # nearest multiple; exact halves go away from zero (60 deg at 1.6 deg -> 60.8)
        steps = wanted / step
        angle = math.copysign(math.floor(abs(steps) + 0.5 + 1e-9), steps) * step
    note = None
    if step is not None and abs(angle - wanted) > 1e-9:
        note = (
            f"rotation {degrees:g} deg is not a whole number of columns for every polar sensor "
            f"(common step {math.degrees(step):.4g} deg); evaluated at "
            f"{math.degrees(angle):.4g} deg"
        )
    shown = math.degrees(angle)
    return QueryVariant(
        key=f"rot{shown:g}".replace(".", "_"), label=f"rot {shown:g} deg", angle=angle
    ), note


def frame_rng(seed: int, frame_id: str) -> np.random.Generator:
    """A generator that depends only on the seed and the frame id."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(frame_id.encode())])


class VariantImages:
    """An image source (``images(ids)``) serving a pipeline's frames under one variant."""

    def __init__(
        self,
        pipeline: Any,
        variant: QueryVariant,
        augmentations: Sequence[Augmentation] = (),
        seed: int = 0,
    ) -> None:
        self.pipeline = pipeline
        self.variant = variant
        self.augmentations = list(augmentations)
        self.seed = seed
        reps: Mapping[str, Representation] = pipeline.representations
        self.on_image = {s: rep.rotation_step is not None for s, rep in reps.items()}

    def _needs_raw(self) -> bool:
        if self.augmentations:
            return True
        return self.variant.angle != 0.0 and not all(self.on_image.values())

    def images(self, ids: Sequence[str]) -> dict[str, np.ndarray]:
        """{sensor: float32 B x C x H x W} of the frames ``ids`` under the variant."""
        if self.variant.clear:
            return self.pipeline.images(ids)
        import torch

        angle = self.variant.angle
        reps: Mapping[str, Representation] = self.pipeline.representations
        if self._needs_raw():
            out = {
                s: np.empty((len(ids), *rep.output_shape), np.float32) for s, rep in reps.items()
            }
            for k, fid in enumerate(ids):
                for sensor, image in self._render(self.pipeline.load_frame(fid)).items():
                    out[sensor][k] = image
        else:
            out = {s: np.asarray(v, np.float32) for s, v in self.pipeline.images(ids).items()}
        if angle != 0.0:
            for sensor, rep in reps.items():
                if self.on_image[sensor]:
                    rotated = rep.rotate_image(
                        torch.from_numpy(np.ascontiguousarray(out[sensor])), angle
                    )
                    out[sensor] = rotated.numpy()
        return out

    def _render(self, frame: Frame) -> dict[str, np.ndarray]:
        """Augment the raw frame, then render; sensors without an image rotation are rendered
        from the rotated raw data (image-rotated sensors are shifted afterwards)."""
        rng = frame_rng(self.seed, frame.id)
        for aug in self.augmentations:
            frame = aug(frame, rng)
        out: dict[str, np.ndarray] = {}
        angle = self.variant.angle
        for sensor, rep in self.pipeline.representations.items():
            if angle != 0.0 and not self.on_image[sensor]:
                source = self.pipeline.sensor_sources[sensor]
                if source not in frame.sensors:
                    raise MprError(
                        f"frame '{frame.id}' has no sensor '{source}'; it has: "
                        f"{', '.join(frame.sensors) or 'none'}"
                    )
                image = rep.render_rotated(frame.sensors[source], angle)
                out[sensor] = np.asarray(image, np.float32)
            else:
                out[sensor] = self.pipeline.render_sensor(sensor, frame)
        return out
