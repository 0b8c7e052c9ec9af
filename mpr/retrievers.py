"""The core's retrievers: FAISS indexes over the descriptors (squared L2, nearest first).

A retriever is a component of kind ``retrievers`` with ``search(database, queries, k) ->
Neighbours``; ``eval.retriever`` chooses one (default ``faiss_<eval.index>``). Methods with a
search of their own (Scan Context's two stages, RaPlace's shift correlation) register theirs.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import MprError
from .registry import Registries
from .settings import plain

if TYPE_CHECKING:  # pragma: no cover
    from .evaluation.retrieval import Neighbours
    from .settings import EvalSettings


class FaissRetriever:
    """Exact or approximate FAISS search; ``kind`` is ``flat``, ``hnsw`` or ``ivf``."""

    kind = "flat"

    def __init__(self, chunk: int = 4096) -> None:
        self.chunk = int(chunk)

    @property
    def name(self) -> str:
        return f"faiss_{self.kind}"

    def search(self, database: np.ndarray, queries: np.ndarray, k: int) -> Neighbours:
        from .evaluation.retrieval import search

        return search(database, queries, k, self.kind, chunk=self.chunk)


class FlatRetriever(FaissRetriever):
    """Exact search (``IndexFlatL2``)."""

    kind = "flat"


class HNSWRetriever(FaissRetriever):
    """Approximate graph search (``IndexHNSWFlat``, M 32, efSearch 128)."""

    kind = "hnsw"


class IVFRetriever(FaissRetriever):
    """Approximate inverted-file search (``IVF<n>,Flat``, nprobe = nlist / 8)."""

    kind = "ivf"


class Bf16ExactRetriever:
    """Exact search from a bf16 shortlist checked against its error bound (queries that fail
    the check go to FAISS flat): :mod:`mpr.evaluation.bf16_search`. Faster than ``faiss_flat``
    on CPUs with AMX-bf16 for large databases; ``group`` rows per group, ``groups`` groups
    searched exactly per query."""

    name = "bf16_exact"

    def __init__(self, group: int = 16, groups: int = 8) -> None:
        if int(group) < 1 or int(groups) < 1:
            raise MprError(f"bf16_exact: group and groups must be >= 1, got {group}, {groups}")
        self.group, self.groups = int(group), int(groups)
        self._index: Any = None  # the index of the last database searched
        self._key: tuple[Any, ...] = ()

    def search(self, database: np.ndarray, queries: np.ndarray, k: int) -> Neighbours:
        from .evaluation.bf16_search import Bf16ExactIndex
        from .evaluation.retrieval import checked_pair, ordered

        database, queries = checked_pair(database, queries)
        key = _array_key(database)
        if self._index is None or key != self._key:
            # built once per database: the queries of every condition, or one query at a time
            # from a place database, reuse its bf16 copy
            self._index, self._key = Bf16ExactIndex(database, self.group, self.groups), key
        dist, rows = self._index.search(queries, k)
        return ordered(rows, dist)


def _array_key(x: np.ndarray) -> tuple[Any, ...]:
    """Which array ``x`` is (its buffer and shape) and a sample of its rows, so that a new
    array, or one whose sampled rows changed, is indexed again."""
    picks = np.linspace(0, len(x) - 1, num=min(len(x), 64)).astype(np.int64)
    return (x.__array_interface__["data"][0], x.shape, hash(x[picks].tobytes()))


CORE_RETRIEVERS: dict[str, type] = {
    "faiss_flat": FlatRetriever,
    "faiss_hnsw": HNSWRetriever,
    "faiss_ivf": IVFRetriever,
    "bf16_exact": Bf16ExactRetriever,
}


def descriptor_grids(
    x: np.ndarray, rows: int, cols: int, what: str, owner: str, names: str, dtype: type
) -> np.ndarray:
    """N x rows x cols view of flattened grid descriptors for a retriever that compares grids
    (``owner`` and its settings ``names`` are named when the size does not fit)."""
    x = np.asarray(x, dtype=dtype)
    if x.ndim != 2 or x.shape[1] != rows * cols:
        raise MprError(
            f"{owner}: {what} descriptors must be N x {rows} * {cols} = {rows * cols}; got "
            f"shape {x.shape} (set the retriever's {names} to the representation's)"
        )
    return x.reshape(len(x), rows, cols)


def register_core_retrievers(registries: Registries) -> None:
    """Register the FAISS retrievers under the plugin name ``core``."""
    for name, cls in CORE_RETRIEVERS.items():
        registries.retrievers.register(name, cls, plugin="core")


def retriever_config(index: str) -> dict[str, str]:
    """The retriever ``eval.index`` stands for when ``eval.retriever`` is not set."""
    return {"name": f"faiss_{index}"}


def chosen_retriever(settings: EvalSettings) -> dict[str, Any]:
    """The retriever config a recipe's ``eval`` section chooses: ``eval.retriever``, else
    the FAISS retriever of ``eval.index``. ``mpr eval`` and ``PlaceDatabase`` both use it."""
    if settings.retriever is not None:
        return dict(plain(settings.retriever))
    return retriever_config(settings.index)


def build_retriever(
    registries: Registries, config: Mapping[str, Any], path: str = "eval.retriever"
) -> Any:
    """The retriever of ``config`` from the registries (``path`` is named in errors)."""
    return registries.retrievers.build(config, path=path)
