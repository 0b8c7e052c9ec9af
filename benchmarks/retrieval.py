"""Descriptor retrieval at scale: exact and approximate FAISS search over synthetic drives.

Usage::

    .venv/bin/python benchmarks/retrieval.py [--size 1000000] [--queries 2000] [--dim 512]
        [--threads 2] [--indexes Flat,Bf16Exact,IVF4096_Flat,IVF4096_PQ64x4fs_RFlat,HNSW32]

The database is one long random-walk drive (1 m steps, a slowly turning heading, reflected at
the edges of a square town sized so that the drive passes most places about twice). A frame's
descriptor is a smooth function of where it was taken (random Fourier features of the position
at 10 m and 50 m length scales, mapped to ``--dim`` dimensions) plus noise, L2-normalised: so
descriptors cluster along the trajectory and at revisits, like learned place descriptors, not
like uniform noise. Queries are revisits: a random database frame's position moved by up to
3 m, with fresh (stronger) noise.

For each index it reports the build time (training included), the memory per descriptor (the
serialised index over the database size), the search time per query with all queries in one
batched call and one query at a time, and the top-1 agreement with exact search (``Flat``,
inner product = cosine). For exact search it also reports place recall@1 (the top-1 frame
within 5 m of the query's true position), a check that the synthetic structure is
retrievable. Approximate indexes are swept over their search-time knob (``nprobe`` for IVF,
``efSearch`` for HNSW).

Index names are FAISS factory strings with ``_`` for ``,`` (``IVF4096_Flat`` is
``IVF4096,Flat``); IVF indexes train on ``--train-size`` database descriptors; ``_RFlat``
re-ranks the best ``64 k`` candidates with exact distances (it keeps the raw descriptors).

``Bf16Exact`` is mpr's ``bf16_exact`` retriever, not a FAISS index: one bf16 matrix product
per query block (AMX on CPUs that have it) keeps the best groups of 16 consecutive rows, which
are searched exactly in fp32; a bound on the bf16 error checks that nothing outside them can be
nearer, and the queries that fail the check are searched with FAISS flat
(:mod:`mpr.evaluation.bf16_search`). It keeps the fp32 descriptors and a bf16 copy. Its
searches are in squared L2, which ranks unit descriptors as the inner product does.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import faiss
import numpy as np
import torch

from mpr.evaluation.bf16_search import Bf16ExactIndex

SCALES_M = (10.0, 50.0)
FEATURES_PER_SCALE = 64
CHUNK = 65536
#: Candidates re-ranked with exact distances per result by a refined (``_RFlat``) index.
REFINE_K_FACTOR = 64
#: A retrieved frame this close to the query's true position counts as the right place.
PLACE_RADIUS_M = 5.0


@dataclass
class Drive:
    positions: np.ndarray  # N x 2 metres
    descriptors: np.ndarray  # N x D float32, unit norm


class PlaceField:
    """A smooth map from 2-D position to a unit ``dim``-vector (random Fourier features)."""

    def __init__(self, dim: int, rng: np.random.Generator) -> None:
        freqs = [rng.normal(0.0, 1.0 / s, (2, FEATURES_PER_SCALE)) for s in SCALES_M]
        self.omega = np.concatenate(freqs, axis=1).astype(np.float32)
        self.phase = rng.uniform(0, 2 * math.pi, self.omega.shape[1]).astype(np.float32)
        self.mix = rng.normal(0.0, 1.0, (self.omega.shape[1], dim)).astype(np.float32)

    def __call__(self, positions: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
        out = np.empty((len(positions), self.mix.shape[1]), dtype=np.float32)
        for start in range(0, len(positions), CHUNK):
            p = positions[start : start + CHUNK].astype(np.float32)
            signal = np.cos(p @ self.omega + self.phase) @ self.mix
            signal /= np.linalg.norm(signal, axis=1, keepdims=True)
            scale = noise / math.sqrt(signal.shape[1])
            signal += rng.normal(0.0, scale, signal.shape).astype(np.float32)
            signal /= np.linalg.norm(signal, axis=1, keepdims=True)
            out[start : start + len(p)] = signal
        return out


def random_walk(n: int, side: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` positions 1 m apart, heading drifting by ~3 degrees per step, reflected at the
    edges of a ``side`` x ``side`` square."""
    heading = np.cumsum(rng.normal(0.0, 0.05, n)) + rng.uniform(0, 2 * math.pi)
    steps = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    free = np.cumsum(steps, axis=0) + side / 2
    folded = np.mod(free, 2 * side)  # reflect: fold the free walk into [0, side]
    return np.where(folded > side, 2 * side - folded, folded)


def make_data(size: int, queries: int, dim: int, seed: int) -> tuple[Drive, Drive, np.ndarray]:
    rng = np.random.default_rng(seed)
    field = PlaceField(dim, rng)
    side = math.sqrt(size * 5.0)  # a 10 m wide strip along the drive covers it about twice
    positions = random_walk(size, side, rng)
    database = Drive(positions, field(positions, noise=0.3, rng=rng))
    truth = rng.integers(0, size, queries)
    angle = rng.uniform(0, 2 * math.pi, queries)
    shift = rng.uniform(0, 3.0, queries)[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
    q_positions = positions[truth] + shift
    query = Drive(q_positions, field(q_positions, noise=0.6, rng=rng))
    return database, query, truth


@dataclass
class Row:
    name: str
    build_s: float
    bytes_per_descriptor: float
    batched_ms: float
    single_ms: float
    agreement: float | None  # top-1 agreement with exact (None: the exact index itself)
    place_recall: float  # top-1 within PLACE_RADIUS_M of the query's true position


HEADER = (f"{'index':<34} {'build s':>8} {'B/descr':>8} {'ms/q batch':>11} "
          f"{'ms/q single':>12} {'top-1 = exact':>14} {'place R@1':>10}")


def format_row(r: Row) -> str:
    agree = "(exact)" if r.agreement is None else f"{r.agreement * 100:.2f} %"
    return (f"{r.name:<34} {r.build_s:8.1f} {r.bytes_per_descriptor:8.1f} {r.batched_ms:11.4f} "
            f"{r.single_ms:12.4f} {agree:>14} {r.place_recall * 100:9.2f}%")


def timed_search(
    index: faiss.Index, queries: np.ndarray, singles: int
) -> tuple[np.ndarray, float, float]:
    """Top-1 ids, and milliseconds per query batched and one query at a time."""
    start = time.perf_counter()
    _, ids = index.search(queries, 1)
    batched = (time.perf_counter() - start) / len(queries) * 1e3
    start = time.perf_counter()
    for q in queries[:singles]:
        index.search(q[None], 1)
    single = (time.perf_counter() - start) / max(singles, 1) * 1e3
    return ids[:, 0], batched, single


def index_size(index: faiss.Index) -> int:
    return int(faiss.serialize_index(index).size)


def search_knobs(name: str) -> list[tuple[str, int]]:
    if name.startswith("IVF"):
        return [("nprobe", n) for n in (8, 16, 32, 64)]
    if name.startswith("HNSW"):
        return [("efSearch", n) for n in (64, 128, 256)]
    return [("", 0)]


def set_knob(index: object, knob: str, value: int) -> None:
    """Set the search-time knob (and the re-ranking depth of a refined index)."""
    refine = faiss.downcast_index(index) if isinstance(index, faiss.Index) else None
    if isinstance(refine, faiss.IndexRefine):
        refine.k_factor = REFINE_K_FACTOR
    if knob == "nprobe":
        faiss.extract_index_ivf(index).nprobe = value
    elif knob == "efSearch":
        faiss.downcast_index(index).hnsw.efSearch = value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=1_000_000, help="database descriptors")
    parser.add_argument("--queries", type=int, default=2000, help="query descriptors")
    parser.add_argument("--dim", type=int, default=512, help="descriptor dimension")
    parser.add_argument("--threads", type=int, default=2, help="FAISS (OpenMP) threads")
    parser.add_argument("--singles", type=int, default=100, help="queries searched one by one")
    parser.add_argument("--train-size", type=int, default=131072, help="IVF training sample")
    parser.add_argument("--indexes",
                        default="Flat,Bf16Exact,IVF4096_Flat,IVF4096_PQ64x4fs_RFlat,HNSW32",
                        help="FAISS factory strings, ',' written as '_' (Flat comes first)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    faiss.omp_set_num_threads(args.threads)
    start = time.perf_counter()
    database, query, truth = make_data(args.size, args.queries, args.dim, args.seed)
    print(f"{args.size:,} database and {args.queries:,} query descriptors of {args.dim} dims "
          f"({database.descriptors.nbytes / 2**30:.2f} GiB) made in "
          f"{time.perf_counter() - start:.1f} s; faiss {faiss.__version__}, "
          f"{args.threads} thread(s)")
    names = [n for n in args.indexes.split(",") if n]
    if "Flat" not in names:
        names.insert(0, "Flat")
    names.sort(key=lambda n: n != "Flat")
    print(HEADER)
    xb, xq = database.descriptors, query.descriptors
    exact: np.ndarray | None = None
    rows: list[Row] = []
    for name in names:
        factory = name.replace("_", ",")
        start = time.perf_counter()
        if name == "Bf16Exact":
            torch.set_num_threads(args.threads)
            index = Bf16ExactIndex(xb)
        else:
            index = faiss.index_factory(args.dim, factory, faiss.METRIC_INNER_PRODUCT)
        if not getattr(index, "is_trained", True):
            sample = np.random.default_rng(1).choice(len(xb), min(args.train_size, len(xb)),
                                                     replace=False)
            index.train(xb[np.sort(sample)])
        if isinstance(index, Bf16ExactIndex):
            per_descriptor = float(index.fp32.element_size() * index.fp32.shape[1]
                                   + index.bf16.element_size() * index.bf16.shape[1])
        else:
            index.add(xb)
            per_descriptor = index_size(index) / len(xb)
        build = time.perf_counter() - start
        for knob, value in search_knobs(name):
            set_knob(index, knob, value)
            ids, batched, single = timed_search(index, xq, args.singles)
            label = f"{name} {knob}={value}" if knob else name
            near = np.linalg.norm(database.positions[ids] - query.positions, axis=1) <= 5.0
            if exact is None:
                exact = ids
            agreement = None if label == "Flat" else float((ids == exact).mean())
            rows.append(Row(label, build, per_descriptor, batched, single, agreement,
                            float(near.mean())))
            print(f"  {format_row(rows[-1])}", flush=True)
        if isinstance(index, Bf16ExactIndex):
            print(f"  {name}: {index.stats.certified} queries answered by the checked bf16 "
                  f"shortlist, {index.stats.fallback} searched with FAISS flat", flush=True)
        del index
    print(f"\n{HEADER}")
    for r in rows:
        print(format_row(r))
    print(f"\nplace R@1: the top-1 frame lies within {PLACE_RADIUS_M:g} m of the query's true "
          f"position ({len(set(truth.tolist()))} distinct query places)")


if __name__ == "__main__":
    main()
