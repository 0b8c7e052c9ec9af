"""AutoPlace's RCS re-ranking: a histogram of the radar cross sections of a scan's static
points, and a retriever that re-orders the best descriptor matches by histogram divergence."""

from __future__ import annotations

import numpy as np
import torch

from mpr.errors import MprError
from mpr.evaluation.retrieval import Neighbours, search
from mpr.frames import PointCloud, SensorData

from .static_bev import StaticRadarBEV

RCS_FIELD = "rcs"


class RCSHistogram(StaticRadarBEV):
    """A 1 x 1 x ``bins`` image: the share of the static points (AutoPlace's dynamic point
    removal, as ``static_radar_bev``) within ``max_range`` whose RCS (field ``rcs``, dBsm)
    falls in each of ``bins`` equal bins over [``rcs_min``, ``rcs_max``); points outside that
    range are left out. A scan without such points renders all zeros. A histogram does not
    change when the sensor turns."""

    accepts: tuple[type, ...] = (PointCloud,)
    registered_name = "rcs_histogram"

    def __init__(
        self,
        bins: int = 25,
        rcs_min: float = -10.0,
        rcs_max: float = 40.0,
        max_range: float = 80.0,
        max_radial_speed: float = 0.5,
    ) -> None:
        """
        Args:
            bins: histogram bins (the ``bins`` of the ``autoplace_rcs`` retriever).
            rcs_min: lower edge of the first bin (dBsm).
            rcs_max: upper edge of the last bin (dBsm).
            max_range: points farther than this (m, in x and y) are left out, as in the BEV.
            max_radial_speed: dynamic point removal as in ``static_radar_bev`` (m/s; negative:
                keep every point).
        """
        if bins < 1 or not rcs_max > rcs_min:
            raise MprError(
                f"rcs_histogram needs bins >= 1 and rcs_max > rcs_min; got bins {bins}, "
                f"rcs_min {rcs_min}, rcs_max {rcs_max}"
            )
        super().__init__(rows=1, cols=1, max_range=max_range, max_radial_speed=max_radial_speed)
        self.bins = int(bins)
        self.rcs_min = float(rcs_min)
        self.rcs_max = float(rcs_max)

    @property
    def output_shape(self) -> tuple[int, int, int]:
        return (1, 1, self.bins)

    def render(self, data: SensorData) -> np.ndarray:
        if not isinstance(data, PointCloud):
            raise MprError(f"rcs_histogram renders radar point clouds, not {type(data)}")
        if RCS_FIELD not in data.fields:
            raise MprError(
                f"rcs_histogram needs the point field '{RCS_FIELD}'; this cloud has "
                f"{', '.join(data.fields)}"
            )
        cloud = self.static_points(data)
        pts = np.asarray(cloud.points, dtype=np.float64)
        near = (np.abs(pts[:, 0]) <= self.max_range) & (np.abs(pts[:, 1]) <= self.max_range)
        rcs = pts[near, cloud.fields.index(RCS_FIELD)]
        counts, _ = np.histogram(rcs, bins=self.bins, range=(self.rcs_min, self.rcs_max))
        total = counts.sum()
        share = counts / total if total else np.zeros(self.bins)
        return share.astype(np.float32).reshape(1, 1, self.bins)

    def rotate_image(self, image: torch.Tensor, angle: float) -> torch.Tensor:
        return image

    def render_rotated(self, data: SensorData, angle: float) -> np.ndarray:
        return self.render(data)


def histograms(x: np.ndarray, eps: float) -> np.ndarray:
    """Rows of non-negative histogram parts (any scale, e.g. L2-normalised) as distributions,
    each bin raised by ``eps`` before normalising (so no bin is zero; an empty histogram
    becomes uniform)."""
    h = np.clip(np.asarray(x, dtype=np.float64), 0.0, None)
    total = h.sum(axis=1, keepdims=True)
    h = np.divide(h, total, out=np.zeros_like(h), where=total > 0) + eps
    return h / h.sum(axis=1, keepdims=True)


def kl_divergence(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """KL(p || q) of distributions without zero bins, along the last axis."""
    return np.sum(p * np.log(p / q), axis=-1)


class RCSReRankRetriever:
    """AutoPlace's retrieval: the ``candidates`` nearest database rows by the spatial
    descriptor (exact squared L2, FAISS flat), re-ranked by ``(1 - alpha) * that distance +
    alpha * KL(query histogram || candidate histogram)``.

    A descriptor is the spatial part followed by the RCS histogram part: its last ``bins``
    columns (the recipe puts the ``rcs_histogram`` branch last in ``descriptor``). When ``k``
    is larger than ``candidates``, the next rows follow in spatial order (with their combined
    scores), so the re-ranked first rows do not depend on ``k``.
    """

    def __init__(
        self, bins: int = 25, candidates: int = 10, alpha: float = 0.5, eps: float = 1e-5
    ) -> None:
        if bins < 1 or candidates < 1 or not 0.0 <= alpha <= 1.0 or not eps > 0:
            raise MprError(
                f"autoplace_rcs needs bins >= 1, candidates >= 1, alpha in [0, 1] and eps > 0; "
                f"got bins {bins}, candidates {candidates}, alpha {alpha}, eps {eps}"
            )
        self.bins = int(bins)
        self.candidates = int(candidates)
        self.alpha = float(alpha)
        self.eps = float(eps)

    @property
    def name(self) -> str:
        return "autoplace_rcs"

    def _split(self, what: str, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] <= self.bins:
            raise MprError(
                f"autoplace_rcs: {what} descriptors must be N x (spatial + {self.bins}) with the "
                f"RCS histogram last; got shape {x.shape} (set the retriever's bins to the "
                "rcs_histogram's and put its branch last in descriptor)"
            )
        return np.ascontiguousarray(x[:, : -self.bins]), x[:, -self.bins :]

    def search(self, database: np.ndarray, queries: np.ndarray, k: int) -> Neighbours:
        """The ``k`` best re-ranked rows per query, best first (ties by database index)."""
        db_space, db_hist = self._split("database", database)
        q_space, q_hist = self._split("query", queries)
        if len(db_space) == 0:
            raise MprError("the database is empty: nothing to retrieve from")
        k = max(1, min(int(k), len(db_space)))
        first = search(db_space, q_space, max(k, self.candidates))
        cand = first.indices  # Q x max(k, candidates), all found (exact search)
        p = histograms(q_hist, self.eps)
        cand_p = histograms(db_hist[cand.ravel()], self.eps).reshape(*cand.shape, self.bins)
        kl = kl_divergence(p[:, None, :], cand_p)
        score = (1.0 - self.alpha) * first.distances.astype(np.float64) + self.alpha * kl
        n = min(self.candidates, cand.shape[1])
        order = np.lexsort((cand[:, :n], score[:, :n]), axis=1)
        tail = np.broadcast_to(np.arange(n, cand.shape[1]), (len(cand), cand.shape[1] - n))
        order = np.concatenate([order, tail], axis=1)[:, :k]
        indices = np.take_along_axis(cand, order, axis=1)
        distances = np.take_along_axis(score, order, axis=1).astype(np.float32)
        return Neighbours(indices=indices, distances=distances)
