"""Training parts: ground truth, mining, tuple plans, augmentation, losses, inference, devices."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from toys import training as toys

import mpr
from mpr.data.split import Split, SplitFrame
from mpr.devices import autocast, check_precision, resolve_device
from mpr.errors import RecipeError, TrainingError
from mpr.inference import compute_branch_descriptors, compute_descriptors
from mpr.settings import AugmentSettings
from mpr.training.augment import QueryAugmenter
from mpr.training.losses import build_losses, total_loss
from mpr.training.tuples import (
    build_ground_truth,
    mine_negatives,
    plan_epoch,
    random_negatives,
)
from mpr.validate import build_spec
from mpr.views import Renderer, common_rotation_step


@pytest.fixture(autouse=True)
def _toys() -> None:
    toys.register(mpr.get_registries())


def line_split(n_db: int = 30, n_q: int = 10) -> Split:
    db = [SplitFrame(f"d{i}", 2.0 * i, 0.0) for i in range(n_db)]
    q = [SplitFrame(f"q{i}", 6.0 * i + 1.0, 0.5) for i in range(n_q)]
    return Split("line", database=db, train_query=q)


def test_ground_truth_radii_and_dropped_queries() -> None:
    split = line_split()
    split.train_query.append(SplitFrame("far", 500.0, 0.0))
    gt = build_ground_truth(split, 3.0, 10.0, 4)
    assert gt.dropped == ["far"] and gt.num_queries == 10
    db = np.array([[f.x, f.y] for f in split.database])
    for i, f in enumerate(split.train_query[:10]):
        d = np.hypot(db[:, 0] - f.x, db[:, 1] - f.y)
        pos = gt.pos_indices[gt.pos_indptr[i] : gt.pos_indptr[i + 1]]
        assert set(pos) == set(np.flatnonzero(d <= 3.0))
        assert np.array_equal(gt.near_mask(np.array([i]))[0], d <= 10.0)
    with pytest.raises(TrainingError, match="negative_radius"):
        build_ground_truth(split, 10.0, 3.0, 4)


def test_mining_picks_closest_descriptors_beyond_radius() -> None:
    split = line_split()
    gt = build_ground_truth(split, 3.0, 10.0, 4)
    rng = np.random.default_rng(0)
    q, db = rng.normal(size=(10, 5)), rng.normal(size=(30, 5))
    neg = mine_negatives(gt, q, db, 4)
    for i in range(10):
        d = ((db - q[i]) ** 2).sum(1)
        d[gt.near_mask(np.array([i]))[0]] = np.inf
        assert np.array_equal(neg[i], np.argsort(d, kind="stable")[:4])
    pool = np.arange(0, 30, 2)
    pooled = mine_negatives(gt, q, db[pool], 4, pool=pool)
    assert np.isin(pooled, pool).all()
    tiny = mine_negatives(gt, q, db[:2], 4, pool=np.arange(2), rng=np.random.default_rng(1))
    assert not gt.near_mask(np.arange(10))[np.arange(10)[:, None], tiny].any()


def test_random_negatives_and_plans_are_seeded() -> None:
    gt = build_ground_truth(line_split(), 3.0, 10.0, 4)
    a = random_negatives(gt, 4, np.random.default_rng(5))
    assert np.array_equal(a, random_negatives(gt, 4, np.random.default_rng(5)))
    assert not gt.near_mask(np.arange(10))[np.arange(10)[:, None], a].any()
    assert all(len(set(row)) == 4 for row in a)
    plan = plan_epoch(gt, a, np.random.default_rng(2), batch_size=3)
    assert plan.num_steps(3) == 3 and len(set(plan.queries)) == 9  # last partial batch dropped
    near_pos = gt.near_mask(plan.queries)[np.arange(9), plan.positives]
    assert near_pos.all()
    with pytest.raises(TrainingError, match="fewer than train.batch_size"):
        plan_epoch(gt, a, np.random.default_rng(2), batch_size=11)


def test_common_rotation_step() -> None:
    assert common_rotation_step({"lidar": 2 * math.pi / 900, "radar": 2 * math.pi / 225}) == (
        pytest.approx(2 * math.pi / 225)
    )
    assert common_rotation_step({"a": 2 * math.pi / 6, "b": 2 * math.pi / 4}) == pytest.approx(
        math.pi
    )
    assert common_rotation_step({"cart": None}) is None
    with pytest.raises(RecipeError, match="does not divide a full turn"):
        common_rotation_step({"odd": 1.0})


def augmenter(representations: dict, **settings) -> tuple[QueryAugmenter, toys.LoopDataset]:
    dataset = toys.LoopDataset()
    aug = QueryAugmenter(Renderer(representations), AugmentSettings(**settings), dataset.load)
    return aug, dataset


def rendered(reps: dict, frame) -> dict:
    return {s: torch.from_numpy(r.render(frame.sensors[s])) for s, r in reps.items()}


def test_rotation_is_one_angle_consistent_with_rendering_rotated_data() -> None:
    reps = {"lidar": toys.PolarPoints(), "radar": toys.PolarScanRep()}
    aug, dataset = augmenter(reps)
    assert aug.step == pytest.approx(2 * math.pi / 8)
    frame = dataset.load("1-004")
    images = rendered(reps, frame)
    rng = np.random.default_rng(0)
    angles = set()
    for _ in range(6):
        angle, dx, dy = aug.draw(rng)
        angles.add(round(angle / aug.step, 9))
        out = aug.apply(frame.id, images, angle)
        for s, rep in reps.items():
            honest = torch.from_numpy(rep.render_rotated(frame.sensors[s], angle))
            assert torch.allclose(out[s], honest), (s, angle)
    assert all(a == int(a) for a in angles) and len(angles) > 1


def test_sensor_without_rotation_step_is_rendered_rotated_and_translation_moves_points() -> None:
    reps = {"lidar": toys.CartesianPoints()}
    aug, dataset = augmenter(reps, translation=4.0)
    frame = dataset.load("0-003")
    images = rendered(reps, frame)
    from mpr.frames import translate_sensor_data

    out = aug.apply(frame.id, images, 1.0, 2.0, -1.0)
    moved = translate_sensor_data(frame.sensors["lidar"], 2.0, -1.0)
    expected = reps["lidar"].render_rotated(moved, 1.0)
    assert np.array_equal(out["lidar"].numpy(), expected)
    assert not np.array_equal(expected, images["lidar"].numpy())
    _, dx, dy = aug.draw(np.random.default_rng(1))
    assert abs(dx) <= 4.0 and abs(dy) <= 4.0 and (dx, dy) != (0.0, 0.0)

    radar_aug, _ = augmenter({"radar": toys.PolarScanRep()}, translation=4.0)
    radar_images = rendered(radar_aug.renderer.representations, frame)
    out = radar_aug.apply(frame.id, radar_images, 0.0, 1.0, 0.0)
    moved_scan = translate_sensor_data(frame.sensors["radar"], 1.0, 0.0)
    expected_radar = radar_aug.renderer.representations["radar"].render(moved_scan)
    assert np.array_equal(out["radar"].numpy(), expected_radar)


def losses_spec(losses: list) -> object:
    return build_spec({**toys.recipe(Path("unused")), "losses": losses}, mpr.get_registries())


def test_losses_weighted_scheduled_and_nan_named() -> None:
    terms = build_losses(losses_spec(
        [{"name": "train_toy_triplet"}, {"name": "train_toy_decaying", "weight": 2.0},
         {"name": "train_toy_triplet", "margin": 0.1}],
    ))
    assert [t.name for t in terms] == ["train_toy_triplet", "train_toy_decaying",
                                       "train_toy_triplet_2"]
    d = torch.nn.functional.normalize(torch.randn(2, 5, 4), dim=-1)
    total, values = total_loss(terms, {"descriptor": d}, epoch=3, where="epoch 3, step 1")
    plain = terms[0].module({"descriptor": d}, 3).item()
    assert values["train_toy_decaying"] == pytest.approx(2.0 * 0.25 * plain)
    assert total.item() == pytest.approx(sum(values.values()))
    bad = build_losses(losses_spec([{"name": "train_toy_triplet", "nan_from_epoch": 1}]))
    with pytest.raises(TrainingError, match="loss 'train_toy_triplet' is nan at epoch 3, step 1"):
        total_loss(bad, {"descriptor": d}, epoch=3, where="epoch 3, step 1")
    with pytest.raises(RecipeError, match="no 'losses'"):
        build_losses(losses_spec([]))
    with pytest.raises(RecipeError, match="losses.0.weight: expected float"):
        losses_spec([{"name": "train_toy_triplet", "weight": "big"}])


class CountingSource:
    def __init__(self) -> None:
        self.batches: list[int] = []

    def images(self, ids):
        self.batches.append(len(ids))
        idx = torch.tensor([int(i) for i in ids], dtype=torch.float32)
        return {"x": idx[:, None, None, None].expand(-1, 1, 2, 2).numpy()}


class TinyModel(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.lin = torch.nn.Linear(4, 3)

    def forward(self, inputs):
        a = self.lin(inputs["x"].flatten(1))
        return {"branch": a, "descriptor": torch.nn.functional.normalize(a, dim=1)}


def test_inference_streams_batches_in_eval_mode() -> None:
    model, source = TinyModel(), CountingSource()
    ids = [str(i) for i in range(10)]
    seen: list[tuple[int, int]] = []
    out = compute_descriptors(
        model, source, ids, 4, "cpu", "fp32", progress=lambda d, t: seen.append((d, t))
    )
    assert source.batches == [4, 4, 2] and out.shape == (10, 3) and out.dtype == np.float32
    assert seen[-1] == (10, 10) and model.training
    full = model({"x": torch.tensor(source.images(ids)["x"])})["descriptor"].detach().numpy()
    assert np.allclose(out, full, atol=1e-6)
    both = compute_branch_descriptors(model, source, ids, 3, "cpu", "bf16")
    assert set(both) == {"branch", "descriptor"} and both["branch"].dtype == np.float32
    assert np.allclose(both["descriptor"], full, atol=0.05)  # bf16 autocast


def test_devices_and_precision() -> None:
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type in ("cpu", "cuda")
    with pytest.raises(RecipeError, match="valid: auto, cpu, cuda"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(RecipeError, match="CUDA is not available"):
            resolve_device("cuda")
    with pytest.raises(RecipeError, match="valid: fp32, bf16"):
        check_precision("fp16")
    with autocast(torch.device("cpu"), "bf16"):
        y = torch.nn.Linear(4, 4)(torch.randn(2, 4))
    assert y.dtype == torch.bfloat16


def test_untranslatable_sensor_fails_before_training(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mpr import views
    from mpr.training import train

    def untranslatable(data: object, dx: float, dy: float) -> object:
        raise TypeError(f"cannot translate {type(data).__name__}")

    monkeypatch.setattr(views, "translate_sensor_data", untranslatable)
    recipe = toys.recipe(tmp_path, augment={"rotation": True, "translation": 4.5})
    with pytest.raises(TrainingError, match="sensor '(lidar|radar)' cannot be translated"):
        train(build_spec(recipe, mpr.get_registries()), quiet=True)
    assert not (tmp_path / "runs").exists()


def test_channels_last_on_the_cpu_only_under_bf16(monkeypatch: pytest.MonkeyPatch) -> None:
    from mpr.devices import prepare_model, use_channels_last

    monkeypatch.delenv("MPR_CHANNELS_LAST", raising=False)
    cpu = torch.device("cpu")
    assert not use_channels_last(cpu) and not use_channels_last(cpu, "fp32")
    assert use_channels_last(cpu, "bf16")
    conv = prepare_model(torch.nn.Conv2d(3, 4, 3), cpu, "bf16")
    assert conv.weight.is_contiguous(memory_format=torch.channels_last)
    monkeypatch.setenv("MPR_CHANNELS_LAST", "0")
    assert not use_channels_last(cpu, "bf16")
