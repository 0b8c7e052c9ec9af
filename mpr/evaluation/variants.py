"""The query variants of an evaluation: clear, rotated by a yaw angle, or under a weather model.

Only the queries change; the database stays clear and unrotated. A variant is rendered as a
view (``mpr.views``): all sensors of a query turn by the same angle, so the angle must be a
whole number of columns for every polar sensor; one that is not is rounded to the nearest
common step, and the report says so. An angle that is a whole turn is the clear row itself.

Weather models are augmentations (``registries.augmentations``) applied to the raw frame with
a generator seeded from the recipe seed and the frame id, so results do not depend on batching.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..errors import RecipeError
from ..registry import Registries
from ..settings import EvalSettings
from ..views import TURN, Renderer, View, ViewImages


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


def variant_memo_key(variant: QueryVariant) -> str:
    """What a query rendered under ``variant`` depends on besides the frame, the seed and the
    representations: the angle and the augmentation configs."""
    import json

    return json.dumps({"angle": variant.angle, "augmentations": variant.augmentations},
                      sort_keys=True, default=str)


def weather_variant(config: Mapping[str, Any]) -> QueryVariant:
    settings = ", ".join(f"{k}={v}" for k, v in config.items() if k != "name")
    label = f"{config['name']}" + (f" ({settings})" if settings else "")
    return QueryVariant(key=variant_key(config), label=label, augmentations=[dict(config)])


def rotation_variant(degrees: float, renderer: Renderer) -> tuple[QueryVariant, str | None]:
    """The variant for a requested angle and, when it had to be rounded, a note saying so."""
    wanted = math.radians(float(degrees))
    step = renderer.rotation_step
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


def is_whole_turn(angle: float) -> bool:
    """Is ``angle`` (radians) a multiple of a full turn (no rotation at all)?"""
    turns = angle / TURN
    return abs(turns - round(turns)) < 1e-9


def _turns(degrees: Sequence[float], renderer: Renderer) -> list[tuple[QueryVariant, str | None]]:
    """(variant, rounding note or None) for each angle of ``degrees`` that turns at all, in
    order, repeats kept."""
    pairs = [rotation_variant(float(deg), renderer) for deg in degrees]
    return [(variant, note) for variant, note in pairs if not is_whole_turn(variant.angle)]


def plan_variants(
    settings: EvalSettings,
    renderer: Renderer,
    rotate: Sequence[float] | None,
    weather: Sequence[str | Mapping[str, Any]] | None,
) -> tuple[list[QueryVariant], list[str]]:
    """The clear row, then one per rotation angle, then one per weather model; and notes.

    ``rotate`` (degrees) and ``weather`` default to ``eval.rotate`` and add to
    ``eval.query_augmentations``; a variant that repeats an earlier one (``0`` or ``360``
    degrees is the clear row) is left out.
    """
    variants = [QueryVariant()]
    seen = {""}
    turns = _turns(settings.rotate if rotate is None else rotate, renderer)
    notes = [note for _, note in turns if note]
    for variant, _ in turns:
        if variant.key not in seen:
            seen.add(variant.key)
            variants.append(variant)
    configs = list(settings.query_augmentations) + list(weather or [])
    for spec in configs:
        config = parse_weather(spec) if isinstance(spec, str) else dict(spec)
        if "name" not in config:
            raise RecipeError(f"query augmentation {config!r} needs a 'name' key")
        variant = weather_variant(config)
        if variant.key not in seen:
            seen.add(variant.key)
            variants.append(variant)
    return variants, notes


def database_turns(
    settings: EvalSettings, renderer: Renderer
) -> tuple[list[QueryVariant], list[str]]:
    """The turns ``eval.database_rotations`` asks the database to be described at as well
    (rounded as query rotations are; whole turns and repeats left out), and notes."""
    turns: list[QueryVariant] = []
    notes: list[str] = []
    for turn, note in _turns(settings.database_rotations, renderer):
        if turn.key in {t.key for t in turns}:
            continue
        turns.append(turn)
        if note:
            notes.append(f"eval.database_rotations: {note}")
    if turns:
        shown = ", ".join(f"{math.degrees(t.angle):g}" for t in turns)
        notes.append(f"the database is also described turned by {shown} deg; each database "
                     "frame counts at its nearest copy")
    return turns, notes


def database_copies(
    pipeline: Any, turns: Sequence[QueryVariant], registries: Registries, seed: int
) -> list[tuple[str, Any]]:
    """(label suffix, image source) of the database as described, then turned by each of
    ``turns`` (:func:`database_turns`): copy ``c`` of the searched database."""
    return [("", pipeline)] + [
        (f" {turn.label}", ViewImages(pipeline, variant_view(turn, registries), seed))
        for turn in turns
    ]


def variant_view(variant: QueryVariant, registries: Registries) -> View:
    """The view that renders a variant's queries (its augmentations built)."""
    augmentations = tuple(registries.augmentations.build(dict(c)) for c in variant.augmentations)
    return View(angle=variant.angle, augmentations=augmentations)
