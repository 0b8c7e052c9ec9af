"""Views: a frame as seen by sensors turned by a yaw angle, moved by (dx, dy) and under a chain
of augmentations (weather, jitter), rendered by each sensor's representation.

This is the one place that re-renders frames under a change; training augmentation
(``mpr.training.augment``), evaluation variants (``mpr.evaluation.variants``) and
``DataPipeline.render_frame`` all use it.

All sensors of a view turn by the same angle, so they stay aligned. A sensor whose
representation has a ``rotation_step`` turns on its (prepared) image: ``rotate_image``, a
column shift; any other is rendered again from the rotated raw data (``render_rotated``). A
translation or an augmentation changes the raw data, so every sensor is rendered again from
the changed frame (and sensors with a step are then turned on the image).
"""

from __future__ import annotations

import contextlib
import math
import zlib
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from .components import Augmentation, Representation
from .errors import DatasetError, MprError, RecipeError
from .frames import Frame, SensorData, translate_sensor_data

TURN = 2.0 * math.pi


class UntranslatableSensor(MprError):
    """A view moves a sensor whose data cannot be translated."""

    def __init__(self, sensor: str, reason: str) -> None:
        self.sensor = sensor
        super().__init__(f"sensor '{sensor}' cannot be translated ({reason})")


@dataclass(frozen=True)
class View:
    """How the sensors see a frame: turned by ``angle`` (radians, counter-clockwise), moved by
    (``dx``, ``dy``) metres in their own frame, under ``augmentations`` (applied in order)."""

    angle: float = 0.0
    dx: float = 0.0
    dy: float = 0.0
    augmentations: tuple[Augmentation, ...] = ()

    @property
    def moved(self) -> bool:
        return self.dx != 0.0 or self.dy != 0.0

    @property
    def changes_data(self) -> bool:
        """Does the view change the raw data (so every sensor is rendered again)?"""
        return self.moved or bool(self.augmentations)

    @property
    def identity(self) -> bool:
        return self.angle == 0.0 and not self.changes_data


def columns_per_turn(sensor: str, step: float) -> int:
    """How many steps make a full turn; the step must divide 2pi."""
    n = TURN / step if step > 0 else float("nan")
    if not math.isfinite(n) or abs(n - round(n)) > 1e-6 * max(n, 1.0):
        raise RecipeError(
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


def frame_rng(seed: int, frame_id: str) -> np.random.Generator:
    """A generator that depends only on the seed and the frame id (not on batching)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(frame_id.encode())])


def sensor_data(frame: Frame, sensor: str, source: str) -> SensorData:
    """The data of recipe sensor ``sensor`` (dataset sensor ``source``) in ``frame``."""
    if source not in frame.sensors:
        named = f" (recipe sensor '{sensor}')" if sensor != source else ""
        raise DatasetError(
            frame.sources[0] if frame.sources else frame.id,
            f"frame '{frame.id}' has no sensor '{source}'{named}; it has: "
            f"{', '.join(frame.sensors) or 'none'}",
        )
    return frame.sensors[source]


class Renderer:
    """Renders the recipe sensors of frames, plainly or under a :class:`View`.

    ``sources`` maps recipe sensors to dataset sensors; ``names`` gives each sensor's
    representation name for error messages.
    """

    def __init__(
        self,
        representations: Mapping[str, Representation],
        sources: Mapping[str, str] | None = None,
        names: Mapping[str, str] | None = None,
    ) -> None:
        self.representations = dict(representations)
        self.sources = {s: (sources or {}).get(s, s) for s in self.representations}
        self.names = {s: (names or {}).get(s, type(r).__name__)
                      for s, r in self.representations.items()}
        self.steps = {s: rep.rotation_step for s, rep in self.representations.items()}

    @property
    def rotation_step(self) -> float | None:
        """The common step of every sensor's rotation (None: any angle)."""
        return common_rotation_step(self.steps)

    def raw_sensors(self, view: View) -> list[str]:
        """The sensors ``view`` renders from the raw frame (the others turn on the image)."""
        if view.changes_data:
            return list(self.representations)
        if view.angle != 0.0:
            return [s for s, step in self.steps.items() if step is None]
        return []

    def needs_frame(self, view: View) -> bool:
        return bool(self.raw_sensors(view))

    def render(self, sensor: str, frame: Frame) -> np.ndarray:
        """One sensor's C x H x W float32 image of ``frame``."""
        data = sensor_data(frame, sensor, self.sources[sensor])
        return self._checked(sensor, self.representations[sensor].render(data))

    def _checked(self, sensor: str, image: Any) -> np.ndarray:
        rep = self.representations[sensor]
        image = np.ascontiguousarray(image, dtype=np.float32)
        if image.shape != tuple(rep.output_shape):
            raise RecipeError(
                f"representation '{self.names[sensor]}' of sensor '{sensor}' rendered shape "
                f"{image.shape}, but its output_shape is {tuple(rep.output_shape)}"
            )
        return image

    def turn(self, sensor: str, images: np.ndarray, angle: float) -> np.ndarray:
        """Turn a sensor's image (C x H x W) or batch (B x C x H x W) on the image."""
        if angle == 0.0:
            return images
        import torch

        tensor = torch.from_numpy(np.ascontiguousarray(images, dtype=np.float32))
        return self.representations[sensor].rotate_image(tensor, angle).numpy()

    def render_view(
        self,
        frame: Frame | None,
        view: View,
        images: Mapping[str, np.ndarray] | None = None,
        rng: np.random.Generator | None = None,
    ) -> dict[str, np.ndarray]:
        """{sensor: C x H x W float32} of one frame under ``view``.

        ``images`` are the frame's plain images (e.g. from the prepared cache), used for the
        sensors the view does not render from raw data; ``frame`` is needed only when some
        sensor is (see :meth:`raw_sensors`). ``rng`` drives the augmentations.
        """
        raw = set(self.raw_sensors(view) if images is not None else self.representations)
        if raw and frame is None:
            raise MprError("a view that re-renders raw data needs the frame")
        if frame is not None and view.augmentations:
            gen = rng if rng is not None else frame_rng(0, frame.id)
            for augmentation in view.augmentations:
                frame = augmentation(frame, gen)
        out: dict[str, np.ndarray] = {}
        for sensor, rep in self.representations.items():
            if sensor not in raw:
                assert images is not None
                out[sensor] = self.turn(sensor, images[sensor], view.angle)
                continue
            assert frame is not None
            data = sensor_data(frame, sensor, self.sources[sensor])
            if view.moved:
                try:
                    data = translate_sensor_data(data, view.dx, view.dy)
                except TypeError as exc:
                    raise UntranslatableSensor(sensor, str(exc)) from None
            if self.steps[sensor] is None:
                rendered = rep.render_rotated(data, view.angle) if view.angle else rep.render(data)
                out[sensor] = self._checked(sensor, rendered)
            else:
                out[sensor] = self.turn(sensor, self._checked(sensor, rep.render(data)), view.angle)
        return out


class ArrayMemo:
    """A bounded, least-recently-used memo of {name: array} values by key, in memory; a value
    larger than the bound is not kept."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self.bytes = 0
        self.hits = 0
        self.misses = 0
        self._values: OrderedDict[tuple, dict[str, np.ndarray]] = OrderedDict()

    def get(self, key: tuple) -> dict[str, np.ndarray] | None:
        found = self._values.get(key)
        if found is None:
            self.misses += 1
            return None
        self._values.move_to_end(key)
        self.hits += 1
        return found

    def put(self, key: tuple, value: dict[str, np.ndarray]) -> None:
        size = sum(int(v.nbytes) for v in value.values())
        if size > self.max_bytes or key in self._values:
            return
        self._values[key] = value
        self.bytes += size
        while self.bytes > self.max_bytes:
            _, old = self._values.popitem(last=False)
            self.bytes -= sum(int(v.nbytes) for v in old.values())


class RenderedViews(ArrayMemo):
    """A bounded memo of sensor images rendered under a view, in memory and, given a
    ``folder``, on disk (:class:`mpr.view_store.ViewStore`) for other processes.

    Evaluations that read the same prepared dataset with the same views and seed (a study's
    recipes with one seed) render each weather query once. A key is one sensor's: the view's
    key, the seed, the sensor's cache entry (dataset and representation settings) and the
    frame id. A dataset loads every sensor of a frame whichever the recipe reads, so a sensor's
    image does not depend on the recipe's other sensors: a LiDAR-only, a radar-only and a
    fusion recipe share their images, and a hit is the image that would have been rendered.
    """

    def __init__(self, max_bytes: int, folder: str | Path | None = None) -> None:
        super().__init__(max_bytes)
        from .view_store import ViewStore

        self.store = ViewStore(folder) if folder is not None else None

    def image(self, key: tuple, shape: Sequence[int]) -> np.ndarray | None:
        """The image of ``key`` (a group key, then the frame id) from memory, else disk."""
        found = self.get(key)
        if found is not None:
            return found["image"]
        if self.store is None:
            return None
        image = self.store.get(key[:-1], key[-1], shape)
        if image is not None:
            self.put(key, {"image": image}, keep=False)
        return image

    def put(self, key: tuple, value: dict[str, np.ndarray], keep: bool = True) -> None:
        """Remember ``value`` (and, with ``keep`` and a store, write it to disk)."""
        super().put(key, value)
        if keep and self.store is not None:
            self.store.put(key[:-1], key[-1], value["image"])


_ACTIVE_MEMO: list[RenderedViews] = []

MemoT = TypeVar("MemoT", bound=ArrayMemo)


@contextlib.contextmanager
def active_memo_block(stack: list[MemoT], memo: MemoT) -> Iterator[MemoT]:
    """``memo`` on top of ``stack`` (the memos in use) for the block."""
    stack.append(memo)
    try:
        yield memo
    finally:
        stack.remove(memo)


@contextlib.contextmanager
def shared_memo_block(stack: list[MemoT], make: Callable[[], MemoT]) -> Iterator[MemoT]:
    """The memo on top of ``stack`` if one is in use (the block shares it), else ``make()``'s,
    in use for the block."""
    if stack:
        yield stack[-1]
    else:
        with active_memo_block(stack, make()) as memo:
            yield memo


@contextlib.contextmanager
def remembered_views(max_bytes: int = 3 << 30,
                     folder: str | Path | None = None) -> Iterator[RenderedViews]:
    """Within the block, :class:`ViewImages` given a ``memo_key`` share rendered images (and
    keep them in ``folder`` when given, for other processes and later blocks)."""
    with active_memo_block(_ACTIVE_MEMO, RenderedViews(max_bytes, folder)) as memo:
        yield memo


@contextlib.contextmanager
def shared_views(max_bytes: int = 3 << 30,
                 folder: str | Path | None = None) -> Iterator[RenderedViews]:
    """:func:`remembered_views` unless a memo is active already, which the block then uses
    (a study worker keeps one memo over all the parts it runs)."""
    with shared_memo_block(_ACTIVE_MEMO, lambda: RenderedViews(max_bytes, folder)) as memo:
        yield memo


class ViewImages:
    """An image source (``images(ids)``) serving a pipeline's frames under one view; the
    augmentations of frame ``id`` draw from ``frame_rng(seed, id)``.

    ``memo_key`` names the view (e.g. its augmentation configs); with one, frames rendered
    from raw data are remembered inside :func:`remembered_views`.
    """

    def __init__(self, pipeline: Any, view: View, seed: int = 0,
                 memo_key: str | None = None) -> None:
        self.pipeline = pipeline
        self.view = view
        self.seed = seed
        self.memo_key = memo_key
        self.renderer: Renderer = pipeline.renderer

    def _memo(self) -> tuple[RenderedViews, dict[str, tuple]] | None:
        """The memo in use and each sensor's group key (its key without the frame id)."""
        entry_path = getattr(self.pipeline, "entry_path", None)
        if not _ACTIVE_MEMO or self.memo_key is None or entry_path is None:
            return None
        return _ACTIVE_MEMO[-1], {s: (self.memo_key, self.seed, str(entry_path(s)))
                                  for s in self.renderer.representations}

    def _remembered(self, memo: tuple[RenderedViews, dict[str, tuple]] | None,
                    frame_id: str) -> dict[str, np.ndarray] | None:
        """Every sensor's image of ``frame_id`` from the memo, or None if one is missing."""
        if memo is None:
            return None
        found: dict[str, np.ndarray] = {}
        for sensor, group in memo[1].items():
            shape = self.renderer.representations[sensor].output_shape
            image = memo[0].image((*group, frame_id), shape)
            if image is None:
                return None
            found[sensor] = image
        return found

    def images(self, ids: Sequence[str]) -> dict[str, np.ndarray]:
        """{sensor: float32 B x C x H x W} of the frames ``ids`` under the view."""
        view, renderer = self.view, self.renderer
        if view.identity:
            return dict(self.pipeline.images(ids))
        if not renderer.needs_frame(view):
            batch = self.pipeline.images(ids)
            return {s: renderer.turn(s, np.asarray(v, np.float32), view.angle)
                    for s, v in batch.items()}
        raw = renderer.raw_sensors(view)
        reps = renderer.representations
        out = {s: np.empty((len(ids), *rep.output_shape), np.float32) for s, rep in reps.items()}
        memo = self._memo()
        found = {k: self._remembered(memo, fid) for k, fid in enumerate(ids)}
        todo = [k for k in range(len(ids)) if found.get(k) is None]
        plain = (self.pipeline.images([ids[k] for k in todo])
                 if todo and len(raw) < len(reps) else None)
        for n, k in enumerate(todo):
            fid = ids[k]
            images = {s: np.asarray(v[n]) for s, v in plain.items()} if plain is not None else None
            frame = self.pipeline.load_frame(fid)
            rendered = renderer.render_view(frame, view, images, frame_rng(self.seed, fid))
            if memo:
                for sensor, image in rendered.items():
                    memo[0].put((*memo[1][sensor], fid), {"image": np.array(image)})
            found[k] = rendered
        for k, rendered in found.items():
            for sensor, image in rendered.items():
                out[sensor][k] = image
        return out
