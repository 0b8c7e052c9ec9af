"""Training tuples: 1 query + 1 positive + k negatives, with hard-negative mining.

Following the reference implementation: a query's positive is drawn uniformly from the
database frames within ``positive_radius``; its negatives are, with mining, the k database
frames beyond ``negative_radius`` closest to the query in descriptor space (descriptors of the
current model in eval mode), else k distinct frames beyond the radius drawn at random. Queries
are shuffled every epoch and cut into batches (an incomplete last batch is dropped).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from ..data.split import Split, positions
from ..errors import TrainingError


@dataclass
class GroundTruth:
    """Which database frames may serve each training query as positive / must not be negative.

    Neighbour lists are stored flat (CSR): query i's positives are
    ``pos_indices[pos_indptr[i]:pos_indptr[i + 1]]``; ``near_*`` lists every database frame
    within the negative radius (never a negative).
    """

    query_ids: list[str]
    db_ids: list[str]
    pos_indptr: np.ndarray
    pos_indices: np.ndarray
    near_indptr: np.ndarray
    near_indices: np.ndarray
    dropped: list[str]

    @property
    def num_queries(self) -> int:
        return len(self.query_ids)

    def near_mask(self, rows: np.ndarray) -> np.ndarray:
        """Boolean len(rows) x num_db: database frames within the negative radius of each row."""
        mask = np.zeros((len(rows), len(self.db_ids)), dtype=bool)
        starts, ends = self.near_indptr[rows], self.near_indptr[rows + 1]
        counts = ends - starts
        row_of = np.repeat(np.arange(len(rows)), counts)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        flat = np.arange(int(counts.sum())) - np.repeat(first - starts, counts)
        mask[row_of, self.near_indices[flat]] = True
        return mask


def _csr(lists: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    lengths = np.array([len(x) for x in lists], dtype=np.int64)
    indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    indices = np.concatenate(lists).astype(np.int64) if lists else np.zeros(0, np.int64)
    return indptr, indices


def build_ground_truth(
    split: Split, positive_radius: float, negative_radius: float, negatives: int
) -> GroundTruth:
    """Positives and near frames of the split's training queries against its database.

    A query is dropped (listed in ``dropped``) when it has no positive other than itself or
    fewer than ``negatives`` database frames beyond ``negative_radius``.
    """
    if negative_radius < positive_radius:
        raise TrainingError(
            f"data.negative_radius ({negative_radius}) must not be smaller than "
            f"data.positive_radius ({positive_radius})"
        )
    db, queries = split.database, split.train_query
    if not db or not queries:
        raise TrainingError(
            f"split '{split.name}' has {len(db)} database frames and {len(queries)} training "
            "queries; training needs both"
        )
    db_ids = [f.id for f in db]
    db_xy, q_xy = positions(db), positions(queries)
    tree = cKDTree(db_xy)
    pos_lists = tree.query_ball_point(q_xy, positive_radius)
    near_lists = tree.query_ball_point(q_xy, negative_radius)
    db_index = {fid: i for i, fid in enumerate(db_ids)}
    keep_ids: list[str] = []
    kept_pos: list[np.ndarray] = []
    kept_near: list[np.ndarray] = []
    dropped: list[str] = []
    for frame, pos, near in zip(queries, pos_lists, near_lists, strict=True):
        self_index = db_index.get(frame.id, -1)
        pos_arr = np.array(sorted(i for i in pos if i != self_index), dtype=np.int64)
        near_arr = np.array(sorted(near), dtype=np.int64)
        if len(pos_arr) == 0 or len(db_ids) - len(near_arr) < negatives:
            dropped.append(frame.id)
            continue
        keep_ids.append(frame.id)
        kept_pos.append(pos_arr)
        kept_near.append(near_arr)
    if not keep_ids:
        raise TrainingError(
            f"split '{split.name}': no training query has a positive within "
            f"{positive_radius} m and {negatives} negatives beyond {negative_radius} m "
            f"({len(queries)} queries, {len(db_ids)} database frames); check the radii in "
            "data.positive_radius / data.negative_radius and train.negatives"
        )
    pos_indptr, pos_indices = _csr(kept_pos)
    near_indptr, near_indices = _csr(kept_near)
    return GroundTruth(
        keep_ids, db_ids, pos_indptr, pos_indices, near_indptr, near_indices, dropped
    )


def choose_positives(gt: GroundTruth, rng: np.random.Generator) -> np.ndarray:
    """One positive database index per query, uniform among its positives."""
    counts = np.diff(gt.pos_indptr)
    pick = np.floor(rng.random(gt.num_queries) * counts).astype(np.int64)
    return gt.pos_indices[gt.pos_indptr[:-1] + np.minimum(pick, counts - 1)]


def _k_smallest(scores: np.ndarray, k: int) -> np.ndarray:
    """Per row, the column indices of the k smallest scores, ascending (ties by index)."""
    part = np.argpartition(scores, k - 1, axis=1)[:, :k]
    vals = np.take_along_axis(scores, part, axis=1)
    order = np.lexsort((part, vals), axis=1)
    return np.take_along_axis(part, order, axis=1)


def mine_negatives(
    gt: GroundTruth,
    query_desc: np.ndarray,
    db_desc: np.ndarray,
    k: int,
    pool: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    chunk: int = 1024,
) -> np.ndarray:
    """num_queries x k database indices: the frames beyond the negative radius closest to each
    query in descriptor space (squared L2, ties by index).

    ``db_desc`` holds the descriptors of the database frames ``pool`` (sorted database
    indices; None = the whole database, in order). A query with fewer than k candidates in
    the pool gets random negatives from the whole database (drawn from ``rng``).
    """
    cols = np.arange(len(gt.db_ids)) if pool is None else np.asarray(pool, dtype=np.int64)
    if query_desc.shape[0] != gt.num_queries or db_desc.shape[0] != len(cols):
        raise TrainingError(
            f"mining got {query_desc.shape[0]} query / {db_desc.shape[0]} database descriptors "
            f"for {gt.num_queries} queries / {len(cols)} database frames"
        )
    q = torch.from_numpy(np.ascontiguousarray(query_desc, dtype=np.float32))
    d = torch.from_numpy(np.ascontiguousarray(db_desc, dtype=np.float32))
    d_sq = (d * d).sum(1)
    out = np.empty((gt.num_queries, k), dtype=np.int64)
    short_rows: list[np.ndarray] = []
    for start in range(0, gt.num_queries, chunk):
        rows = np.arange(start, min(start + chunk, gt.num_queries))
        qc = q[rows]
        dist = ((qc * qc).sum(1, keepdim=True) + d_sq[None, :] - 2.0 * qc @ d.T).numpy()
        dist = dist.astype(np.float64)
        blocked = gt.near_mask(rows)[:, cols]
        dist[blocked] = np.inf
        short = (~blocked).sum(1) < k
        if short.any():
            short_rows.append(rows[short])
        if len(cols) >= k:
            dist[short] = 0.0  # filled below; keeps _k_smallest well defined
            out[rows] = cols[_k_smallest(dist, k)]
    if short_rows:
        rows = np.concatenate(short_rows)
        sub = _subset(gt, rows)
        out[rows] = random_negatives(sub, k, rng or np.random.default_rng(0))
    return out


def _subset(gt: GroundTruth, rows: np.ndarray) -> GroundTruth:
    """The ground truth of some queries only."""
    near = [gt.near_indices[gt.near_indptr[i] : gt.near_indptr[i + 1]] for i in rows]
    pos = [gt.pos_indices[gt.pos_indptr[i] : gt.pos_indptr[i + 1]] for i in rows]
    pos_indptr, pos_indices = _csr(pos)
    near_indptr, near_indices = _csr(near)
    ids = [gt.query_ids[i] for i in rows]
    return GroundTruth(ids, gt.db_ids, pos_indptr, pos_indices, near_indptr, near_indices, [])


def random_negatives(
    gt: GroundTruth, k: int, rng: np.random.Generator, chunk: int = 1024
) -> np.ndarray:
    """num_queries x k distinct database indices beyond the negative radius, at random."""
    out = np.empty((gt.num_queries, k), dtype=np.int64)
    for start in range(0, gt.num_queries, chunk):
        rows = np.arange(start, min(start + chunk, gt.num_queries))
        scores = rng.random((len(rows), len(gt.db_ids)))
        scores[gt.near_mask(rows)] = np.inf
        out[rows] = _k_smallest(scores, k)
    return out


@dataclass
class EpochPlan:
    """One epoch's tuples in training order: query, positive and negative indices."""

    queries: np.ndarray  # (T,) indices into GroundTruth.query_ids
    positives: np.ndarray  # (T,) database indices
    negatives: np.ndarray  # (T, k) database indices

    def num_steps(self, batch_size: int) -> int:
        return len(self.queries) // batch_size

    def batch(self, step: int, batch_size: int) -> slice:
        return slice(step * batch_size, (step + 1) * batch_size)

    def to_state(self) -> dict[str, torch.Tensor]:
        return {
            "queries": torch.from_numpy(self.queries.copy()),
            "positives": torch.from_numpy(self.positives.copy()),
            "negatives": torch.from_numpy(self.negatives.copy()),
        }

    @classmethod
    def from_state(cls, state: dict[str, torch.Tensor]) -> EpochPlan:
        return cls(
            state["queries"].numpy().astype(np.int64),
            state["positives"].numpy().astype(np.int64),
            state["negatives"].numpy().astype(np.int64),
        )


def plan_epoch(
    gt: GroundTruth,
    negatives: np.ndarray,
    rng: np.random.Generator,
    batch_size: int,
    max_steps: int = 0,
) -> EpochPlan:
    """Shuffle the queries, draw their positives and keep whole batches (at most
    ``max_steps`` of them when it is positive)."""
    if gt.num_queries < batch_size:
        raise TrainingError(
            f"{gt.num_queries} usable training queries are fewer than train.batch_size "
            f"({batch_size}); lower train.batch_size"
        )
    positives = choose_positives(gt, rng)
    order = rng.permutation(gt.num_queries)
    steps = gt.num_queries // batch_size
    if max_steps > 0:
        steps = min(steps, max_steps)
    order = order[: steps * batch_size]
    return EpochPlan(order, positives[order], negatives[order])
