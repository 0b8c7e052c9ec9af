"""Query gates: range profiles, fitting on a database, the factors, the recipe checks and the
study fingerprints (a gate is a retrieval setting: it never retrains)."""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest

import mpr
from mpr.evaluation.query_gate import (
    apply_gates,
    fit_gate,
    part_columns,
    range_profiles,
)
from mpr.recipe import load_recipe
from mpr.spec import GateSpec
from mpr.study import _drop_late_defaults, fingerprint, training_fingerprint
from mpr.validate import build_spec, check_recipe


def polar_images(rng: np.random.Generator, n: int, far: float = 1.0) -> np.ndarray:
    """n x 1 x 8 x 16 counts falling off with range; ``far`` scales the outer half."""
    rows = np.linspace(4.0, 1.0, 8)
    rows[4:] *= far
    return rng.poisson(np.broadcast_to(rows[:, None], (n, 1, 8, 16))).astype(np.float32)


def test_a_range_profile_sums_each_row_and_ignores_the_heading() -> None:
    images = polar_images(np.random.default_rng(0), 3)
    profiles = range_profiles(images)
    assert profiles.shape == (3, 8)
    np.testing.assert_allclose(profiles, images.sum(axis=(1, 3)))
    np.testing.assert_allclose(range_profiles(np.roll(images, 5, axis=-1)), profiles)
    with pytest.raises(ValueError, match="B x C x H x W"):
        range_profiles(images[0])


def test_a_gate_fitted_on_a_database_passes_its_like_and_lowers_a_cut_scan() -> None:
    rng = np.random.default_rng(1)
    database = range_profiles(polar_images(rng, 200))
    gate = fit_gate("fusion", GateSpec("lidar", low=0.25, percentile=1.0), database)
    again = fit_gate("fusion", GateSpec("lidar", low=0.25, percentile=1.0), database)
    assert gate.threshold == again.threshold  # nothing random in a fit
    np.testing.assert_array_equal(gate.reference, again.reference)
    # about 1 % of the map's own frames fall below the threshold
    assert np.mean(gate.health(database) < gate.threshold) <= 0.01
    like = range_profiles(polar_images(rng, 50))
    fogged = range_profiles(polar_images(rng, 50, far=0.0))
    assert np.mean(gate.factors(like) == 1.0) >= 0.9
    np.testing.assert_array_equal(gate.factors(fogged), np.full(50, 0.25, np.float32))
    # an empty scan (no returns) counts as degraded, without a division by zero
    assert gate.factors(np.zeros((1, 8)))[0] == np.float32(0.25)
    with pytest.raises(ValueError, match="at least one database frame"):
        fit_gate("fusion", GateSpec("lidar"), np.zeros((0, 8)))


def test_applying_a_gate_scales_only_its_part_of_the_gated_queries() -> None:
    rng = np.random.default_rng(2)
    gate = fit_gate("fusion", GateSpec("lidar", low=0.5), range_profiles(polar_images(rng, 100)))
    profiles = np.concatenate([range_profiles(polar_images(rng, 2)),
                               range_profiles(polar_images(rng, 2, far=0.0))])
    columns = part_columns(["fusion", "radar"], {"fusion": 3, "radar": 2})
    assert columns == {"fusion": slice(0, 3), "radar": slice(3, 5)}
    queries = np.ones((4, 5), np.float32)
    shares = apply_gates(queries, [gate], columns, lambda sensor: profiles)
    assert shares == {"fusion": 0.5}
    np.testing.assert_array_equal(queries[:, 3:], 1.0)
    np.testing.assert_array_equal(queries[:2, :3], 1.0)
    np.testing.assert_array_equal(queries[2:, :3], 0.5)


def study_recipe() -> dict:
    return copy.deepcopy(load_recipe("study/lrfusionpr").data)


@pytest.mark.parametrize(("gate", "path", "words"), [
    ({"sensor": "camera"}, "branches.fusion.gate.sensor", "branch's inputs"),
    ({"sensor": "lidar", "low": 1.5}, "branches.fusion.gate.low", "from 0 to 1"),
    ({"sensor": "lidar", "percentile": 0}, "branches.fusion.gate.percentile", "at most 50"),
    ({"sensor": "lidar", "lo": 0.5}, "branches.fusion.gate.lo", "unknown key"),
    ("lidar", "branches.fusion.gate", "must be a mapping"),
])
def test_a_bad_gate_is_named_with_what_would_be_valid(gate: object, path: str,
                                                      words: str) -> None:
    recipe = study_recipe()
    recipe["branches"]["fusion"]["gate"] = gate
    problems = check_recipe(recipe, mpr.get_registries())
    assert [p.path for p in problems] == [path]
    assert words in problems[0].message


def test_a_gate_changes_the_row_and_never_its_training() -> None:
    reg = mpr.get_registries()
    recipe = study_recipe()
    recipe["branches"]["fusion"].pop("gate", None)
    plain = build_spec(recipe, reg)
    recipe["branches"]["fusion"]["gate"] = {"sensor": "lidar", "low": 0.1, "percentile": 2}
    gated = build_spec(recipe, reg)
    assert gated.branches["fusion"].gate == GateSpec("lidar", 0.1, 2.0)
    assert training_fingerprint(gated) == training_fingerprint(plain)
    assert fingerprint(gated) != fingerprint(plain)
    # a recipe without a gate keeps the fingerprint it had before gates existed
    assert "gate" not in str(plain.to_mapping())
    assert "gate" not in str(_drop_late_defaults(plain.to_mapping(full=True)))
    assert "gate" in str(gated.to_mapping())


def test_a_place_model_of_a_gated_recipe_says_that_it_does_not_gate() -> None:
    from mpr.api import load

    recipe = study_recipe()
    with pytest.warns(UserWarning, match=r"query gate of branch\(es\) fusion is applied by"):
        load(recipe)
    recipe["branches"]["fusion"].pop("gate")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load(recipe)
