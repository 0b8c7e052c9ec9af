"""Views: one angle for every sensor, column shifts where a representation allows them, raw data
rotated and re-rendered elsewhere; translation and augmentations re-render from the frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mpr.components import Augmentation
from mpr.errors import DatasetError, RecipeError
from mpr.evaluation.variants import plan_variants
from mpr.frames import Frame, PointCloud, Pose2D, rotate_sensor_data, translate_sensor_data
from mpr.settings import EvalSettings
from mpr.views import (
    Renderer,
    UntranslatableSensor,
    View,
    ViewImages,
    common_rotation_step,
    frame_rng,
    remembered_views,
)

TURN = 2 * math.pi


class Polar:
    """Point counts per azimuth column: a yaw turn is a column shift."""

    accepts = (PointCloud,)

    def __init__(self, cols: int = 8) -> None:
        self.cols = cols

    @property
    def output_shape(self) -> tuple[int, int, int]:
        return (1, 1, self.cols)

    @property
    def rotation_step(self) -> float:
        return TURN / self.cols

    def render(self, data: PointCloud) -> np.ndarray:
        az = np.mod(np.arctan2(data.points[:, 1], data.points[:, 0]), TURN)
        col = np.minimum((az / self.rotation_step).astype(int), self.cols - 1)
        img = np.zeros(self.output_shape, np.float32)
        np.add.at(img[0, 0], col, 1.0)
        return img

    def rotate_image(self, image: torch.Tensor, angle: float) -> torch.Tensor:
        return torch.roll(image, -round(angle / self.rotation_step), dims=-1)

    def render_rotated(self, data: PointCloud, angle: float) -> np.ndarray:
        return self.render(rotate_sensor_data(data, angle))


class Grid(Polar):
    """x, y counts (no image rotation: rendered again from rotated data)."""

    @property
    def rotation_step(self) -> None:
        return None

    @property
    def output_shape(self) -> tuple[int, int, int]:
        return (1, 4, 4)

    def render(self, data: PointCloud) -> np.ndarray:
        ij = np.clip(((data.points[:, :2] + 10.0) / 5.0).astype(int), 0, 3)
        img = np.zeros(self.output_shape, np.float32)
        np.add.at(img[0], (ij[:, 0], ij[:, 1]), 1.0)
        return img


class Drop(Augmentation):
    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        data = frame.sensors["lidar"]
        keep = rng.random(len(data)) >= 0.5
        return frame.with_sensors(lidar=PointCloud(data.points[keep]))


def frame(fid: str = "f") -> Frame:
    rng = np.random.default_rng(0)
    points = rng.uniform(-9, 9, size=(200, 3)).astype(np.float32)
    return Frame(fid, 0.0, Pose2D(0, 0), {"lidar": PointCloud(points)}, ("f.bin",))


def renderer() -> Renderer:
    return Renderer({"polar": Polar(), "grid": Grid()}, {"polar": "lidar", "grid": "lidar"})


def test_common_rotation_step() -> None:
    assert common_rotation_step({"lidar": TURN / 900, "radar": TURN / 225}) == pytest.approx(
        TURN / 225
    )
    assert common_rotation_step({"a": TURN / 6, "b": TURN / 4}) == pytest.approx(math.pi)
    assert common_rotation_step({"cart": None}) is None
    with pytest.raises(RecipeError, match="does not divide a full turn"):
        common_rotation_step({"odd": 1.0})
    assert renderer().rotation_step == pytest.approx(TURN / 8)


def test_rotation_shifts_columns_or_rerenders_rotated_data() -> None:
    r, f = renderer(), frame()
    plain = {s: r.render(s, f) for s in ("polar", "grid")}
    angle = 3 * TURN / 8
    view = View(angle=angle)
    assert r.raw_sensors(view) == ["grid"]
    out = r.render_view(f, view, plain)
    rotated = rotate_sensor_data(f.sensors["lidar"], angle)
    np.testing.assert_array_equal(out["polar"], Polar().render(rotated))
    np.testing.assert_array_equal(out["grid"], Grid().render(rotated))
    with pytest.raises(Exception, match="needs the frame"):
        r.render_view(None, view, plain)
    assert r.render_view(None, View(), plain)["polar"] is plain["polar"]  # nothing to do


def test_translation_and_augmentations_rerender_every_sensor() -> None:
    r, f = renderer(), frame()
    view = View(angle=TURN / 8, dx=2.0, dy=-1.0)
    assert r.raw_sensors(view) == ["polar", "grid"]
    out = r.render_view(f, view, None)
    moved = translate_sensor_data(f.sensors["lidar"], 2.0, -1.0)
    np.testing.assert_array_equal(out["grid"], Grid().render_rotated(moved, TURN / 8))
    np.testing.assert_array_equal(
        out["polar"], Polar().rotate_image(torch.from_numpy(Polar().render(moved)), TURN / 8)
    )
    dropped = r.render_view(f, View(augmentations=(Drop(),)), None, frame_rng(3, "f"))
    again = r.render_view(f, View(augmentations=(Drop(),)), None, frame_rng(3, "f"))
    np.testing.assert_array_equal(dropped["grid"], again["grid"])
    assert dropped["grid"].sum() < r.render("grid", f).sum()


def test_missing_sensor_and_untranslatable_data_are_named(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    r = Renderer({"radar": Polar()}, {"radar": "sonar"})
    with pytest.raises(DatasetError, match="f.bin: frame 'f' has no sensor 'sonar' \\(recipe sensor"
                       " 'radar'\\); it has: lidar"):
        r.render("radar", frame())

    def untranslatable(data: object, dx: float, dy: float) -> object:
        raise TypeError("no translation for this data")

    import mpr.views

    monkeypatch.setattr(mpr.views, "translate_sensor_data", untranslatable)
    with pytest.raises(UntranslatableSensor, match="sensor 'polar' cannot be translated"):
        renderer().render_view(frame(), View(dx=1.0), None)


def test_view_images_batch_matches_single_frames() -> None:
    class Source:
        renderer = renderer()

        def images(self, ids):
            return {s: np.stack([self.renderer.render(s, frame(i)) for i in ids])
                    for s in ("polar", "grid")}

        def load_frame(self, fid: str) -> Frame:
            return frame(fid)

    source = Source()
    for view in (View(), View(angle=TURN / 4), View(angle=TURN / 8, dx=1.0),
                 View(augmentations=(Drop(),))):
        batch = ViewImages(source, view, seed=5).images(["a", "b"])
        for k, fid in enumerate(["a", "b"]):
            single = source.renderer.render_view(frame(fid), view, None, frame_rng(5, fid))
            for s in ("polar", "grid"):
                np.testing.assert_array_equal(batch[s][k], single[s])


def test_remembered_views_render_each_weather_query_once_per_seed_and_entries() -> None:
    loads: list[str] = []

    class Source:
        renderer = renderer()

        def __init__(self, entry: str = "cache/x") -> None:
            self.entry = entry

        def entry_path(self, sensor: str) -> str:
            return f"{self.entry}/{sensor}"

        def images(self, ids):
            return {s: np.stack([self.renderer.render(s, frame(i)) for i in ids])
                    for s in ("polar", "grid")}

        def load_frame(self, fid: str) -> Frame:
            loads.append(fid)
            return frame(fid)

    view = View(augmentations=(Drop(),))
    plain = ViewImages(Source(), view, seed=5).images(["a", "b"])
    with remembered_views() as memo:
        first = ViewImages(Source(), view, seed=5, memo_key="drop").images(["a", "b"])
        loads.clear()
        again = ViewImages(Source(), view, seed=5, memo_key="drop").images(["b", "a", "c"])
        assert loads == ["c"] and memo.hits == 4  # two sensors of two frames
        for s in ("polar", "grid"):
            np.testing.assert_array_equal(first[s], plain[s])
            np.testing.assert_array_equal(again[s][:2], plain[s][::-1])
        # another seed, view key or prepared entry (representation) is rendered again
        loads.clear()
        ViewImages(Source(), view, seed=6, memo_key="drop").images(["a"])
        ViewImages(Source(), view, seed=5, memo_key="other").images(["a"])
        ViewImages(Source("cache/y"), view, seed=5, memo_key="drop").images(["a"])
        assert loads == ["a", "a", "a"]
    # outside the block, nothing is remembered
    loads.clear()
    ViewImages(Source(), view, seed=5, memo_key="drop").images(["a"])
    assert loads == ["a"]


class Recorded:
    """A pipeline of ``frame`` whose recipe reads ``sensors``; records the frames it loads."""

    def __init__(self, loads: list[str], sensors: tuple[str, ...] = ("polar", "grid")) -> None:
        reps = {"polar": Polar(), "grid": Grid()}
        self.renderer = Renderer({s: reps[s] for s in sensors}, {s: "lidar" for s in sensors})
        self.loads = loads

    def entry_path(self, sensor: str) -> str:
        return f"cache/{sensor}"

    def images(self, ids):
        return {s: np.stack([self.renderer.render(s, frame(i)) for i in ids])
                for s in self.renderer.representations}

    def load_frame(self, fid: str) -> Frame:
        self.loads.append(fid)
        return frame(fid)


def test_a_recipe_of_fewer_sensors_reads_the_images_another_recipe_rendered() -> None:
    loads: list[str] = []
    view = View(augmentations=(Drop(),))
    with remembered_views():
        both = ViewImages(Recorded(loads), view, seed=5, memo_key="drop").images(["a", "b"])
        loads.clear()
        alone = ViewImages(Recorded(loads, ("grid",)), view, seed=5,
                           memo_key="drop").images(["a", "b"])
        assert loads == [] and list(alone) == ["grid"]
        np.testing.assert_array_equal(alone["grid"], both["grid"])


def test_views_kept_on_disk_are_read_by_another_process_equal_to_rendering(tmp_path) -> None:
    loads: list[str] = []
    view = View(augmentations=(Drop(),))
    plain = ViewImages(Recorded(loads), view, seed=5).images(["a", "b"])
    with remembered_views(folder=tmp_path) as memo:  # one process
        ViewImages(Recorded(loads), view, seed=5, memo_key="drop").images(["a", "b"])
        assert memo.store is not None and memo.store.writes == 4
    loads.clear()
    with remembered_views(folder=tmp_path) as memo:  # another: nothing in memory
        again = ViewImages(Recorded(loads), view, seed=5, memo_key="drop").images(["b", "a"])
        assert loads == [] and memo.store is not None and memo.store.reads == 4
    for s in ("polar", "grid"):
        np.testing.assert_array_equal(again[s], plain[s][::-1])
    # a damaged file counts as missing: that frame is rendered again, equal to the first time
    group = next(p for p in tmp_path.iterdir() if p.is_dir())
    next(group.glob("a-*.f32z")).write_bytes(b"not an image")
    loads.clear()
    with remembered_views(folder=tmp_path):
        third = ViewImages(Recorded(loads), view, seed=5, memo_key="drop").images(["a", "b"])
    assert loads == ["a"]
    for s in ("polar", "grid"):
        np.testing.assert_array_equal(third[s], plain[s])


def test_a_view_store_that_cannot_write_warns_once_and_renders(tmp_path, capsys) -> None:
    blocker = tmp_path / "views"
    blocker.write_text("a file where the folder should be")
    loads: list[str] = []
    view = View(augmentations=(Drop(),))
    plain = ViewImages(Recorded(loads), view, seed=5).images(["a", "b"])
    with remembered_views(folder=blocker) as memo:
        got = ViewImages(Recorded(loads), view, seed=5, memo_key="drop").images(["a", "b"])
        assert memo.store is not None and not memo.store.writable
    err = capsys.readouterr().err
    assert err.count("rendered views are no longer kept in") == 1 and str(blocker) in err
    for s in ("polar", "grid"):
        np.testing.assert_array_equal(got[s], plain[s])


def test_remembered_views_stay_within_their_byte_budget() -> None:
    from mpr.views import RenderedViews

    memo = RenderedViews(max_bytes=100)
    for k in range(5):
        memo.put(("k", k), {"s": np.zeros(10, np.float32)})  # 40 bytes each
    assert memo.bytes <= 100 and memo.get(("k", 0)) is None and memo.get(("k", 4)) is not None


def test_rotate_zero_does_not_repeat_the_clear_row() -> None:
    variants, _ = plan_variants(EvalSettings(rotate=(0.0, 90.0, 360.0, 90.0)), renderer(), None,
                                None)
    assert [v.key for v in variants] == ["", "rot90"]
    variants, _ = plan_variants(EvalSettings(), renderer(), [0, -45], None)
    assert [v.key for v in variants] == ["", "rot-45"]
