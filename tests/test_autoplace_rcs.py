"""AutoPlace's RCS histogram and the re-ranking of the best matches by it."""

from __future__ import annotations

import numpy as np
import pytest
from mpr_autoplace.rcs import RCSHistogram, RCSReRankRetriever, histograms, kl_divergence

from mpr.api import load
from mpr.frames import PointCloud
from mpr.placedb import PlaceDatabase

FIELDS = ("x", "y", "z", "rcs", "vx_comp", "vy_comp")


def radar(rows: list[tuple[float, ...]]) -> PointCloud:
    return PointCloud(np.asarray(rows, dtype=np.float32), FIELDS)


def test_the_histogram_counts_the_static_points_in_range() -> None:
    rep = RCSHistogram(bins=5, rcs_min=0.0, rcs_max=10.0, max_range=50.0)
    cloud = radar([
        (10, 0, 0, 1.0, 0, 0),  # bin 0
        (0, 10, 0, 1.5, 0, 0),  # bin 0
        (5, 5, 0, 9.9, 0, 0),  # bin 4
        (10, 0, 0, 5.0, 3, 0),  # moving away at 3 m/s: removed
        (60, 0, 0, 5.0, 0, 0),  # beyond max_range
        (10, 0, 0, 12.0, 0, 0),  # above rcs_max
    ])  # fmt: skip
    image = rep.render(cloud)
    assert image.shape == rep.output_shape == (1, 1, 5)
    np.testing.assert_allclose(image[0, 0], [2 / 3, 0, 0, 0, 1 / 3], rtol=1e-6)
    assert not rep.render(radar([(10, 0, 0, -20.0, 0, 0)])).any()


def test_missing_rcs_and_bad_settings_are_named() -> None:
    cloud = PointCloud(np.zeros((2, 5), np.float32), ("x", "y", "z", "vx_comp", "vy_comp"))
    with pytest.raises(Exception, match="point field 'rcs'"):
        RCSHistogram().render(cloud)
    with pytest.raises(Exception, match="rcs_max > rcs_min"):
        RCSHistogram(rcs_min=5.0, rcs_max=5.0)
    with pytest.raises(Exception, match="alpha in \\[0, 1\\]"):
        RCSReRankRetriever(alpha=1.5)


def descriptors() -> tuple[np.ndarray, np.ndarray]:
    """Entry 0 is the query's nearest spatial neighbour but its RCS histogram is unlike the
    query's; entry 1 is a little farther with the query's histogram; entry 2 is far with
    entry 0's histogram."""
    space_db = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    space_q = np.array([[0.8, 0.6]])  # squared L2: 0.4 to entry 0, 0.8 to entry 1, 3.6 to 2
    hist_q = np.array([[0.9, 0.1, 0.0]])
    hist_db = np.array([[0.0, 0.1, 0.9], [0.9, 0.1, 0.0], [0.0, 0.1, 0.9]])
    db = np.hstack([space_db, hist_db]).astype(np.float32)
    return db, np.hstack([space_q, hist_q]).astype(np.float32)


def test_re_ranking_follows_the_histograms_when_they_disagree() -> None:
    db, q = descriptors()
    spatial = RCSReRankRetriever(bins=3, candidates=3, alpha=0.0).search(db, q, k=3)
    assert spatial.indices.tolist() == [[0, 1, 2]]
    np.testing.assert_allclose(spatial.distances, [[0.4, 0.8, 3.6]], rtol=1e-5)
    found = RCSReRankRetriever(bins=3, candidates=3, alpha=0.5).search(db, q, k=3)
    assert found.indices.tolist() == [[1, 0, 2]]
    p, dbp = histograms(q[:, 2:], 1e-5), histograms(db[:, 2:], 1e-5)
    kl0 = float(kl_divergence(p[0], dbp[0]))
    assert kl0 > 1.0  # the histograms of the query and entry 0 differ
    np.testing.assert_allclose(
        found.distances[0], [0.4, 0.2 + 0.5 * kl0, 1.8 + 0.5 * kl0], rtol=1e-4
    )
    # entry 1 is re-ranked only when it is among the candidates; rows past them keep the
    # spatial order, so the first rows do not depend on k
    narrow = RCSReRankRetriever(bins=3, candidates=1, alpha=0.5)
    assert narrow.search(db, q, k=3).indices.tolist() == [[0, 1, 2]]
    assert narrow.search(db, q, k=1).indices.tolist() == [[0]]
    two = RCSReRankRetriever(bins=3, candidates=2, alpha=0.5)
    assert two.search(db, q, k=3).indices.tolist() == [[1, 0, 2]]
    assert two.search(db, q, k=1).indices.tolist() == [[1]]


def test_equal_histograms_keep_the_spatial_order() -> None:
    db, q = descriptors()
    db[:, 2:] = q[:, 2:]
    found = RCSReRankRetriever(bins=3, candidates=3, alpha=0.5).search(db, q, k=3)
    assert found.indices.tolist() == [[0, 1, 2]]


def test_mis_shaped_descriptors_name_the_bins() -> None:
    with pytest.raises(Exception, match=r"spatial \+ 25"):
        RCSReRankRetriever().search(np.zeros((2, 25)), np.zeros((1, 25)), k=1)


def test_the_recipe_puts_the_histogram_last_and_searches_with_it() -> None:
    model = load("methods/autoplace_rcs", device="cpu", precision="fp32")
    assert model.output_dims == {"radar": 256, "rcs": 25, "descriptor": 281}
    rng = np.random.default_rng(0)
    rows = np.zeros((300, len(FIELDS)), dtype=np.float32)
    rows[:, :2] = rng.uniform(-60, 60, (300, 2))
    rows[:, 3] = rng.uniform(-10, 40, 300)
    cloud = PointCloud(rows, FIELDS)
    d = model.describe({"radar": cloud})
    hist = RCSHistogram().render(cloud)[0, 0]
    np.testing.assert_allclose(d[-25:], hist / np.linalg.norm(hist), rtol=1e-5, atol=1e-6)
    db = PlaceDatabase(model)
    assert db.retriever_config["name"] == "autoplace_rcs"
    db.add(np.stack([d, d]))
    assert [m.index for m in db.query(d, k=2)] == [0, 1]
