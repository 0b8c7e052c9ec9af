"""Exact nearest neighbours from a bf16 shortlist that is checked, not trusted.

The database is cut into groups of ``group`` consecutive rows. One bf16 matrix product per
block of queries (AMX on CPUs that have it) scores every row; each group keeps its best score,
and the ``groups`` best groups of each query are searched exactly in fp32. A bound on the bf16
error then says whether anything outside those groups could still be among the ``k`` nearest:
if the ``k``-th exact score beats every other group's best bf16 score by more than the bound,
the answer is exact. Queries that fail the check are searched again with FAISS flat, so the
result is always the exact top ``k`` (distances are squared L2, computed as ``|q - x|^2``).

Ranking uses ``q . x - |x|^2 / 2``, which orders rows as their squared L2 distance to ``q``
does. The bf16 pass folds ``-|x|^2 / 2`` into the product as one extra column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Unit roundoff of bf16 (8 significant bits).
BF16_EPS = 2.0**-8
#: Rows per query block of the bf16 product; database rows per block.
QUERY_BLOCK = 512
DATABASE_BLOCK = 65536


@dataclass
class ShortlistStats:
    """How many queries the bf16 shortlist answered and how many went to FAISS flat."""

    certified: int = 0
    fallback: int = 0


class Bf16ExactIndex:
    """Exact top-k search over ``database`` (N x D float32) by a checked bf16 shortlist."""

    def __init__(self, database: np.ndarray, group: int = 16, groups: int = 8) -> None:
        import torch

        if group < 1 or groups < 1:
            raise ValueError(f"group and groups must be >= 1, got {group} and {groups}")
        self.torch = torch
        self.group = int(group)
        self.fp32 = torch.from_numpy(np.ascontiguousarray(database, dtype=np.float32))
        n, dim = self.fp32.shape
        self.ntotal, self.dim = n, dim
        half_norms = 0.5 * (self.fp32.double() ** 2).sum(1) if n else torch.zeros(1).double()
        self.half_norms = half_norms.float()
        self.min_half_norm = float(half_norms.min())
        self.max_norm = math.sqrt(2.0 * float(half_norms.max()))
        # rows of (nearly) one length rank by q . x alone; others need the -|x|^2 / 2 column
        self.bias = float(half_norms.max() - half_norms.min()) > 1e-4 * float(half_norms.max())
        pad = (-n) % self.group
        width = dim + int(self.bias)
        width += (-width) % 32  # the bf16 kernels like multiples of 32
        extended = torch.zeros(n + pad, width)
        extended[:n, :dim] = self.fp32
        if self.bias:
            extended[:n, dim] = -half_norms.float()
        self.bf16 = extended.to(torch.bfloat16)
        self.padded = n + pad
        self.groups = min(int(groups), max(1, self.padded // self.group))
        #: database rows per bf16 product (a multiple of ``group``)
        self.block = max(self.group, DATABASE_BLOCK // self.group * self.group)
        self.stats = ShortlistStats()
        self._fallback: Any = None  # FAISS flat over the fp32 rows, built on first need

    def error_bound(self, query_norms: np.ndarray) -> np.ndarray:
        """Largest difference between a bf16 ranking score and the exact one, per query.

        Rounding the inputs to bf16 costs ``2u |q| |x|``, the bias ``u |x|^2 / 2``, the
        bf16 output ``u |score|``; fp32 accumulation adds about ``D 2^-24`` of the scale.
        ``4u`` and ``D 2^-22`` leave a margin over their sum.
        """
        m = self.max_norm
        scale = query_norms * m + (0.5 * m * m if self.bias else 0.0)
        return (4.0 * BF16_EPS + self.dim * 2.0**-22) * scale

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Squared L2 distances and rows of the ``k`` nearest database rows, nearest first."""
        torch = self.torch
        queries = np.ascontiguousarray(queries, dtype=np.float32)
        k = max(1, min(int(k), self.ntotal))
        dist = np.empty((len(queries), k), np.float32)
        rows = np.empty((len(queries), k), np.int64)
        for start in range(0, len(queries), QUERY_BLOCK):
            block = slice(start, start + QUERY_BLOCK)
            dist[block], rows[block] = self._search_block(torch.from_numpy(queries[block]), k)
        return dist, rows

    def _search_block(self, q: Any, k: int) -> tuple[np.ndarray, np.ndarray]:
        torch = self.torch
        nq = q.shape[0]
        extended = torch.zeros(nq, self.bf16.shape[1])
        extended[:, : self.dim] = q
        if self.bias:
            extended[:, self.dim] = 1.0
        qb = extended.to(torch.bfloat16)
        tops, chosen_parts = [], []
        for start in range(0, self.padded, self.block):
            # database rows x queries: the group maximum then runs along contiguous queries
            scores = self.bf16[start : start + self.block] @ qb.T
            block_best = scores.view(-1, self.group, nq).amax(dim=1).T.contiguous().float()
            top, at = block_best.topk(min(self.groups + 1, block_best.shape[1]), dim=1)
            tops.append(top)
            chosen_parts.append(at + start // self.group)
        # the best groups + 1 of the whole database are among the blocks' best groups + 1
        top_all, chosen_all = torch.cat(tops, 1), torch.cat(chosen_parts, 1)
        take = min(self.groups + 1, top_all.shape[1])
        top, at = top_all.topk(take, dim=1)
        chosen = chosen_all.gather(1, at[:, : self.groups])
        # the best bf16 score of any group left out (-inf when every group was taken)
        if take > self.groups:
            outside = top[:, self.groups].double().numpy()
        else:
            outside = np.full(nq, -np.inf)
        members = (chosen[:, :, None] * self.group + torch.arange(self.group)).reshape(nq, -1)
        real = members < self.ntotal  # the last group's padding rows are not rows
        members = torch.where(real, members, torch.zeros_like(members))
        cand = torch.index_select(self.fp32, 0, members.reshape(-1)).view(nq, -1, self.dim)
        dots = torch.bmm(cand, q[:, :, None])[:, :, 0]
        d2 = (q * q).sum(1, keepdim=True) + 2.0 * self.half_norms[members] - 2.0 * dots
        d2 = torch.where(real, d2.clamp_(min=0.0), torch.full_like(d2, torch.inf))
        # nearest first; equal distances by database row, as the FAISS search orders them
        order = np.lexsort((members.numpy(), d2.numpy()), axis=1)[:, :k]
        d2_np = np.take_along_axis(d2.numpy(), order, axis=1)
        rows = np.take_along_axis(members.numpy(), order, axis=1)
        rows = np.where(np.isfinite(d2_np), rows, -1)
        qn = q.double().norm(dim=1).numpy()
        # the k-th row's exact score q . x - |x|^2 / 2 must beat every row left out, whose
        # score is at most (its group's bf16 best + the bound), less |x|^2 / 2 when unbiased
        kth = 0.5 * (qn**2 - d2_np[:, k - 1].astype(np.float64))
        ceiling = outside + self.error_bound(qn) - (0.0 if self.bias else self.min_half_norm)
        ok = np.isfinite(d2_np[:, k - 1]) & (kth > ceiling)
        if not ok.all():
            d2_np[~ok], rows[~ok] = self._flat(q.numpy()[~ok], k)
        self.stats.certified += int(ok.sum())
        self.stats.fallback += int((~ok).sum())
        return d2_np, rows

    def _flat(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        if self._fallback is None:
            import faiss

            self._fallback = faiss.IndexFlatL2(self.dim)
            self._fallback.add(self.fp32.numpy())
        return self._fallback.search(np.ascontiguousarray(queries), k)
