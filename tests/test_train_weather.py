"""Weather on training queries (``train.augment.weather``): drawn per query, applied to the raw
frame before rendering, checked by ``mpr recipe check``, and absent draws when unset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from toys import training as toys

import mpr
from mpr.errors import RecipeError, TrainingError
from mpr.frames import Frame
from mpr.settings import AugmentSettings
from mpr.training.augment import QueryAugmenter
from mpr.validate import build_spec
from mpr.views import Renderer


@pytest.fixture(autouse=True)
def _toys() -> None:
    toys.register(mpr.get_registries())


class EmptyLidar:
    """A weather that removes every LiDAR point (and counts its calls)."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        self.calls += 1
        rng.random()  # like a real weather model, it draws
        lidar = frame.sensors["lidar"]
        empty = lidar.__class__(**{**lidar.__dict__, "points": lidar.points[:0]})
        return frame.__class__(**{**frame.__dict__, "sensors": {**frame.sensors, "lidar": empty}})


def make(weather: list, probability: float, rotation: bool = False) -> tuple:
    dataset = toys.LoopDataset()
    reps = {"lidar": toys.PolarPoints()}
    settings = AugmentSettings(rotation=rotation, weather_probability=probability)
    aug = QueryAugmenter(Renderer(reps), settings, dataset.load, weather=weather)
    frame = dataset.load("1-004")
    images = {"lidar": torch.from_numpy(reps["lidar"].render(frame.sensors["lidar"]))}
    return aug, frame, images


def test_weather_with_probability_one_changes_every_query() -> None:
    weather = EmptyLidar()
    aug, frame, images = make([weather], 1.0)
    out = aug(frame.id, images, np.random.default_rng(0))
    assert weather.calls == 1
    assert float(images["lidar"].abs().sum()) > 0 and float(out["lidar"].abs().sum()) == 0.0


def test_weather_with_probability_zero_leaves_queries_plain() -> None:
    weather = EmptyLidar()
    aug, frame, images = make([weather], 0.0)
    out = aug(frame.id, images, np.random.default_rng(0))
    assert weather.calls == 0 and torch.equal(out["lidar"], images["lidar"])


def test_weather_is_drawn_per_query_at_the_set_rate() -> None:
    weather = EmptyLidar()
    aug, frame, images = make([weather], 0.3)
    rng = np.random.default_rng(5)
    hits = sum(aug.draw_weather(rng) is not None for _ in range(2000))
    assert 0.26 < hits / 2000 < 0.34


def test_without_weather_the_draws_are_unchanged() -> None:
    aug, frame, images = make([], 0.5, rotation=True)
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    aug(frame.id, images, a)
    aug.draw(b)  # what a run without the setting draws
    assert a.random() == b.random()


def test_weather_probability_is_checked() -> None:
    with pytest.raises(TrainingError, match=r"weather_probability must be in \[0, 1\], got 1.5"):
        make([EmptyLidar()], 1.5)


def spec_with(weather: list) -> object:
    recipe = toys.recipe(Path("unused"))
    train = {**recipe.get("train", {}), "augment": {"weather": weather}}
    return build_spec({**recipe, "train": train}, mpr.get_registries())


def test_recipe_check_builds_and_names_weather_components() -> None:
    spec = spec_with([{"name": "fog", "visibility": 50}])
    assert [c.name for c in spec.train.augment.weather] == ["fog"]
    with pytest.raises(RecipeError, match=r"train\.augment\.weather\.1") as info:
        spec_with([{"name": "fog", "visibility": 50}, {"name": "smog"}])
    assert "fog" in str(info.value)  # the valid names are listed
