"""A place database: descriptors of places seen along a drive, with poses and times, searched
for the places a new scan revisits ("have I been here, where, how sure").

On disk a database is a folder (by convention named ``*.mprdb``) holding plain files, loadable
without pickle:

- ``meta.json``: format version, descriptor size, index kind, retriever, score calibration,
  match threshold (when chosen on validation queries), the model's recipe name and source (if
  known), the session it was built from (if known) and one record per entry: ``id``,
  ``stamp`` (s), ``pose`` [x, y, yaw];
- ``descriptors.npy``: N x D float32, row ``i`` is entry ``i`` of ``meta.json``;
- ``index.faiss``: the FAISS index of a ``faiss_flat`` / ``faiss_hnsw`` database (rebuilt
  from the descriptors when absent).

The search is a retriever of the registry, chosen as ``mpr eval`` chooses it
(:func:`mpr.retrievers.chosen_retriever`: the recipe's ``eval.retriever``, else
``faiss_<eval.index>``), so a database of a Scan Context or RaPlace model ranks its entries as
the evaluation does. FAISS flat and HNSW keep an incremental index; any other retriever
searches the stored descriptors. ``meta.json`` records the retriever (``retriever``: its
config); a database written before that field existed is searched with ``faiss_<index>``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import MprError
from .frames import Frame
from .retrievers import build_retriever, chosen_retriever, retriever_config

FORMAT_VERSION = 1
INDEX_KINDS: tuple[str, ...] = ("flat", "hnsw")
META_FILE = "meta.json"
DESCRIPTORS_FILE = "descriptors.npy"
INDEX_FILE = "index.faiss"
#: Retrievers searched through the database's own incremental FAISS index: name -> index kind.
FAISS_INDEXES: dict[str, str] = {"faiss_flat": "flat", "faiss_hnsw": "hnsw"}


class PlaceDatabaseError(MprError):
    """A database that cannot be built, searched, saved or read."""


@dataclass(frozen=True)
class Match:
    """One database entry returned for a query, nearest first."""

    id: str
    index: int
    pose: tuple[float, float, float] | None
    stamp: float | None
    # the retriever's distance: for FAISS squared L2 between L2-normalised descriptors (0 =
    # identical, 4 = opposite); Scan Context / RaPlace: their own (0 = identical)
    distance: float
    score: float  # calibrated probability that the match is the same place, in [0, 1]
    accepted: bool = False  # distance below the database's match threshold

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "index": self.index,
            "pose": list(self.pose) if self.pose is not None else None,
            "stamp": self.stamp,
            "distance": self.distance,
            "score": self.score,
            "accepted": self.accepted,
        }


@dataclass
class ScoreCalibration:
    """``score = 1 / (1 + exp(a * distance + b))``: a logistic fitted to validation matches.

    The default (a = 8, b = -4) puts score 0.5 at squared distance 0.5 (cosine 0.75).
    """

    a: float = 8.0
    b: float = -4.0
    fitted_on: int = 0  # validation pairs it was fitted on (0 = the default)

    def score(self, distance: np.ndarray | float) -> np.ndarray:
        z = np.clip(self.a * np.asarray(distance, dtype=np.float64) + self.b, -60, 60)
        return 1.0 / (1.0 + np.exp(z))

    def distance_for(self, score: float) -> float:
        """The distance at which the score equals ``score`` (a match threshold)."""
        if not 0 < score < 1:
            raise PlaceDatabaseError(f"a score threshold must be in (0, 1), got {score}")
        return (math.log(1.0 / score - 1.0) - self.b) / self.a

    @classmethod
    def fit(
        cls,
        distances: np.ndarray,
        same_place: np.ndarray,
        steps: int = 100,
        ridge: float = 1.0,
    ) -> ScoreCalibration:
        """Logistic regression of ``same_place`` on ``distance``.

        The distances are standardised and the slope gets an L2 penalty ``ridge`` (as a
        logistic regression with C = 1 would), so validation matches that a threshold
        separates perfectly still give a finite, usable slope instead of a step; Newton steps
        are halved until the penalised log-likelihood improves.
        """
        d = np.asarray(distances, dtype=np.float64).ravel()
        y = np.asarray(same_place, dtype=np.float64).ravel()
        if d.shape != y.shape or d.size < 2 or y.min() == y.max():
            raise PlaceDatabaseError(
                "score calibration needs at least one correct and one wrong validation match"
            )
        mu, sigma = float(d.mean()), float(d.std()) or 1.0
        x = np.stack([(d - mu) / sigma, np.ones_like(d)], axis=1)  # p = sigmoid(x @ w)
        penalty = np.array([ridge, 1e-6])

        def loss(w: np.ndarray) -> float:
            z = x @ w
            return float(np.sum(np.logaddexp(0.0, z) - y * z) + 0.5 * penalty @ (w * w))

        w = np.zeros(2)
        current = loss(w)
        for _ in range(steps):
            p = 1.0 / (1.0 + np.exp(-np.clip(x @ w, -60, 60)))
            grad = x.T @ (p - y) + penalty * w
            hess = (x * (p * (1 - p))[:, None]).T @ x + np.diag(penalty)
            step = np.linalg.solve(hess, grad)
            scale = 1.0
            while scale > 1e-6 and loss(w - scale * step) > current:
                scale *= 0.5
            w = w - scale * step
            current = loss(w)
            if np.abs(scale * step).max() < 1e-10:
                break
        # sigmoid(w0 (d - mu) / sigma + w1) = 1 / (1 + exp(a d + b))
        a = -w[0] / sigma
        b = w[0] * mu / sigma - w[1]
        return cls(a=float(a), b=float(b), fitted_on=int(d.size))


@dataclass(frozen=True)
class Threshold:
    """The match threshold chosen on validation queries: the squared distance of max F1.

    A match is accepted when its distance is below ``distance``. ``precision`` and ``recall``
    are those of the validation queries at it (recall over the queries whose top-1 is the
    same place, as ``max_f1`` in ``mpr eval``); ``source`` says which queries they were.
    """

    distance: float
    f1: float | None = None  # None: the threshold was given, not chosen on validation queries
    precision: float | None = None
    recall: float | None = None
    queries: int = 0
    source: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class _Entries:
    ids: list[str] = field(default_factory=list)
    stamps: list[float | None] = field(default_factory=list)
    poses: list[tuple[float, float, float] | None] = field(default_factory=list)


def _as_rows(descriptor: np.ndarray, dim: int | None) -> np.ndarray:
    rows = np.ascontiguousarray(np.atleast_2d(np.asarray(descriptor, dtype=np.float32)))
    if rows.ndim != 2:
        raise PlaceDatabaseError(f"descriptors must be D or N x D, got shape {rows.shape}")
    if dim is not None and rows.shape[1] != dim:
        raise PlaceDatabaseError(f"descriptors have {rows.shape[1]} dimensions; the database {dim}")
    if not np.isfinite(rows).all():
        raise PlaceDatabaseError("descriptors contain NaN or inf values")
    return rows


def _new_index(kind: str, dim: int) -> Any:
    import faiss

    if kind == "flat":
        return faiss.IndexFlatL2(dim)
    if kind == "hnsw":
        index = faiss.IndexHNSWFlat(dim, 32)
        index.hnsw.efConstruction = 80
        index.hnsw.efSearch = 128
        return index
    raise PlaceDatabaseError(f"unknown index '{kind}'; valid: {', '.join(INDEX_KINDS)}")


def _retriever_choice(
    model: Any, index: str | None, retriever: Mapping[str, Any] | str | None
) -> dict[str, Any]:
    """The retriever config of a new database: ``retriever``, else ``faiss_<index>``, else the
    model's recipe's (as ``mpr eval`` chooses it), else ``faiss_flat``."""
    if index is not None and index not in INDEX_KINDS:
        raise PlaceDatabaseError(f"unknown index '{index}'; valid: {', '.join(INDEX_KINDS)}")
    if retriever is not None:
        config = {"name": retriever} if isinstance(retriever, str) else dict(retriever)
        if "name" not in config:
            raise PlaceDatabaseError(f"retriever {config!r}: a retriever config needs a 'name'")
        if index is not None and FAISS_INDEXES.get(str(config["name"])) != index:
            raise PlaceDatabaseError(
                f"index '{index}' and retriever '{config['name']}' disagree: give one of them"
            )
        return config
    if index is not None:
        return retriever_config(index)
    spec = getattr(model, "spec", None)
    if spec is not None:
        return chosen_retriever(spec.eval)
    return retriever_config("flat")


class PlaceDatabase:
    """Descriptors with ids, poses and stamps, searched by a retriever of the registry.

    The retriever is ``retriever`` (a config such as ``{"name": "scan_context", "rings": 20}``
    or a name), else ``faiss_<index>`` (``flat``: exact, or ``hnsw``), else the one ``mpr
    eval`` uses for ``model``'s recipe, else ``faiss_flat``. ``registries`` build it (default:
    the model's, else the installed plugins'). ``model`` (optional) is kept so frames can be
    described; the database itself only needs descriptors.
    """

    def __init__(
        self,
        model: Any = None,
        index: str | None = None,
        dim: int | None = None,
        calibration: ScoreCalibration | None = None,
        retriever: Mapping[str, Any] | str | None = None,
        registries: Any = None,
    ) -> None:
        self.retriever_config = _retriever_choice(model, index, retriever)
        name = str(self.retriever_config["name"])
        #: ``flat`` / ``hnsw`` for the database's own FAISS index, else the retriever's name
        self.index_kind = FAISS_INDEXES.get(name, name)
        self._retriever: Any = None  # searches the stored descriptors (not a FAISS index)
        if name not in FAISS_INDEXES:
            if registries is None:
                spec = getattr(model, "spec", None)
                registries = spec.registries if spec is not None else None
            if registries is None:
                from .plugins import get_registries

                registries = get_registries()
            self._retriever = build_retriever(registries, self.retriever_config, "retriever")
        self.model = model
        self.dim = dim or getattr(model, "descriptor_dim", None)
        self.calibration = calibration or ScoreCalibration()
        self.threshold: Threshold | None = None
        self.recipe_name: str | None = getattr(model, "recipe_name", None)
        self.model_source: str | None = getattr(model, "source", None) or None
        self.session: dict[str, Any] | None = None  # where the entries came from (free form)
        self._entries = _Entries()
        self._blocks: list[np.ndarray] = []
        self._index: Any = None

    def __len__(self) -> int:
        return len(self._entries.ids)

    @property
    def descriptors(self) -> np.ndarray:
        """N x D float32 copy of every stored descriptor, in insertion order."""
        if not self._blocks:
            return np.zeros((0, self.dim or 0), dtype=np.float32)
        if len(self._blocks) > 1:
            self._blocks = [np.concatenate(self._blocks)]
        return self._blocks[0]

    @property
    def match_threshold(self) -> float:
        """The squared distance below which a match is accepted: the validation threshold
        (:meth:`calibrate`), else where the calibrated score is 0.5."""
        if self.threshold is not None:
            return self.threshold.distance
        return self.calibration.distance_for(0.5)

    def _describe(self, data: Any) -> tuple[np.ndarray, list[Frame] | None]:
        """Descriptor rows of ``data`` and, when it holds frames, the frames: descriptors
        pass through; a ``Frame``, a ``{sensor: data}`` dict or a list of them are described
        by the database's model."""
        single = isinstance(data, (Frame, Mapping))
        many = (
            isinstance(data, (list, tuple))
            and len(data) > 0
            and isinstance(data[0], (Frame, Mapping))
        )
        if not single and not many:
            return _as_rows(data, self.dim), None
        if self.model is None:
            raise PlaceDatabaseError(
                "this database has no model to describe frames: make it with "
                "PlaceDatabase(model) (model = mpr.load(...)) or pass descriptors"
            )
        samples = [data] if single else list(data)
        rows = _as_rows(self.model.describe_batch(samples), self.dim)
        frames = [s for s in samples if isinstance(s, Frame)]
        return rows, frames if len(frames) == len(samples) else None

    def add(
        self,
        descriptor: Any,
        pose: Sequence[float] | Sequence[Sequence[float]] | None = None,
        stamp: float | Sequence[float] | None = None,
        id: str | Sequence[str] | None = None,  # noqa: A002 (the documented keyword)
    ) -> list[int]:
        """Add one descriptor (D) or a batch (N x D) with their poses [x, y, yaw], stamps (s)
        and ids (default: the running entry number); returns the new entries' indices.

        ``descriptor`` may also be a ``Frame``, a ``{sensor: data}`` dict or a list of them,
        described by the database's model; a frame's pose, timestamp and id are the
        defaults of ``pose``, ``stamp`` and ``id``.
        """
        rows, frames = self._describe(descriptor)
        if frames is not None:
            pose = [(f.pose.x, f.pose.y, f.pose.yaw) for f in frames] if pose is None else pose
            stamp = [f.timestamp for f in frames] if stamp is None else stamp
            id = [f.id for f in frames] if id is None else id  # noqa: A001
        n = len(rows)
        self.dim = rows.shape[1]
        ids = self._ids(id, n)
        stamps = self._per_row("stamp", stamp, n)
        poses = self._per_row("pose", pose, n, pose=True)
        if self._retriever is None:
            if self._index is None:
                self._index = _new_index(self.index_kind, self.dim)
            self._index.add(rows)
        self._blocks.append(rows.copy())
        start = len(self)
        self._entries.ids.extend(ids)
        self._entries.stamps.extend(None if s is None else float(s) for s in stamps)
        self._entries.poses.extend(
            None if p is None else (float(p[0]), float(p[1]), float(p[2])) for p in poses
        )
        return list(range(start, start + n))

    def _ids(self, given: str | Sequence[str] | None, n: int) -> list[str]:
        if given is None:
            return [str(len(self) + i) for i in range(n)]
        ids = [given] if isinstance(given, str) else [str(i) for i in given]
        if len(ids) != n:
            raise PlaceDatabaseError(f"{len(ids)} ids for {n} descriptors")
        return ids

    @staticmethod
    def _per_row(what: str, value: Any, n: int, pose: bool = False) -> list[Any]:
        if value is None:
            return [None] * n
        arr = np.asarray(value, dtype=np.float64)
        if pose:
            arr = np.atleast_2d(arr)
            if arr.shape != (n, 3):
                raise PlaceDatabaseError(
                    f"poses must be [x, y, yaw] per descriptor; got shape {arr.shape}"
                )
            return list(arr)
        arr = np.atleast_1d(arr)
        if arr.shape != (n,):
            raise PlaceDatabaseError(f"{len(arr)} {what}s for {n} descriptors")
        return list(arr)

    def query(
        self,
        descriptor: Any,
        k: int = 5,
        stamp: float | None = None,
        exclude_recent_s: float = 0.0,
    ) -> list[Match]:
        """The ``k`` nearest entries of one query, nearest first.

        ``descriptor`` is a D descriptor, or a ``Frame`` / ``{sensor: data}`` dict described
        by the database's model (a frame's timestamp is the default ``stamp``). With
        ``stamp`` and ``exclude_recent_s`` > 0, entries newer than ``stamp -
        exclude_recent_s`` are left out (the loop-closure exclusion window: the scans just
        before the query are trivially similar, and later ones are not seen yet). Entries
        without a stamp are never excluded.
        """
        rows, frames = self._describe(descriptor)
        if len(rows) != 1:
            raise PlaceDatabaseError(
                f"query takes one descriptor, got {len(rows)}: use query_batch"
            )
        if stamp is None and frames:
            stamp = frames[0].timestamp
        return self.query_batch(rows, k, None if stamp is None else [stamp], exclude_recent_s)[0]

    def query_batch(
        self,
        descriptors: Any,
        k: int = 5,
        stamps: Sequence[float] | None = None,
        exclude_recent_s: float = 0.0,
    ) -> list[list[Match]]:
        """:meth:`query` for N x D descriptors or a list of frames (``stamps``: one per row;
        for frames their timestamps by default)."""
        rows, frames = self._describe(descriptors)
        if stamps is None and frames is not None:
            stamps = [f.timestamp for f in frames]
        if k < 1:
            raise PlaceDatabaseError(f"k must be at least 1, got {k}")
        if len(self) == 0:
            return [[] for _ in rows]
        if stamps is not None and len(stamps) != len(rows):
            raise PlaceDatabaseError(f"{len(stamps)} stamps for {len(rows)} query descriptors")
        n = len(self)
        want = min(n, k)
        need = np.full(len(rows), want, dtype=np.int64)
        limits = np.zeros(len(rows))
        db_stamps = np.zeros(0)
        excluding = stamps is not None and exclude_recent_s > 0
        if excluding:
            db_stamps = np.array([np.inf if s is None else s for s in self._entries.stamps])
            limits = np.asarray(stamps, dtype=np.float64) - float(exclude_recent_s)
            stamped = np.sort(db_stamps[np.isfinite(db_stamps)])
            eligible = (n - len(stamped)) + np.searchsorted(stamped, limits, side="right")
            need = np.minimum(need, eligible)
        results: list[list[Match]] = [[] for _ in rows]
        todo = np.flatnonzero(need > 0)
        found_k = want
        while len(todo):
            dist, idx = self._search(rows[todo], found_k)
            short: list[int] = []
            for j, qi in enumerate(todo):
                keep = idx[j] >= 0
                if excluding:
                    seen = np.where(keep, db_stamps[np.maximum(idx[j], 0)], np.inf)
                    keep &= ~np.isfinite(seen) | (seen <= limits[qi])
                chosen = np.flatnonzero(keep)[: need[qi]]
                if len(chosen) < need[qi] and found_k < n:
                    short.append(int(qi))  # searched too few: this row again with a larger k
                    continue
                results[qi] = [self._match(int(idx[j, c]), float(dist[j, c])) for c in chosen]
            todo = np.array(short, dtype=np.int64)
            found_k = min(n, found_k * 4)
        return results

    def _search(self, rows: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(distances, indices) of the ``k`` nearest entries of each row, nearest first."""
        if self._retriever is None:
            return self._index.search(rows, k)
        found = self._retriever.search(self.descriptors, rows, k)
        return found.distances, found.indices

    def _match(self, i: int, distance: float) -> Match:
        e = self._entries
        return Match(
            e.ids[i],
            i,
            e.poses[i],
            e.stamps[i],
            distance,
            float(self.calibration.score(distance)),
            distance < self.match_threshold,
        )

    def calibrate(
        self,
        queries: Any,
        positions: np.ndarray,
        radius: float,
        *,
        stamps: Sequence[float] | None = None,
        exclude_recent_s: float = 0.0,
        source: str = "",
    ) -> Threshold:
        """Choose the match threshold and fit the score on validation queries.

        Each query (descriptors or frames) is matched to its nearest entry (with the
        exclusion window, as in :meth:`query`); the match is correct when that entry's pose
        lies within ``radius`` metres of the query's ``positions`` row (x, y). The threshold
        is the distance of max F1 over the validation PR curve (the exact max F1 of
        ``mpr eval``); the logistic score is fitted to the same (distance, correct) pairs,
        unless every match is right or every one wrong (the score then stays as it was).
        """
        from .evaluation.metrics import exact_max_f1

        rows, _ = self._describe(queries)
        xy = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        if len(xy) != len(rows):
            raise PlaceDatabaseError(f"{len(xy)} positions for {len(rows)} validation queries")
        if any(p is None for p in self._entries.poses):
            raise PlaceDatabaseError("calibration needs the pose of every database entry")
        if not len(rows):
            raise PlaceDatabaseError("calibration needs at least one validation query")
        found = self.query_batch(rows, 1, stamps, exclude_recent_s)
        d1 = np.array([m[0].distance if m else np.inf for m in found], dtype=np.float64)
        poses = np.array(self._entries.poses, dtype=np.float64).reshape(-1, 3)
        top = np.array([m[0].index if m else -1 for m in found])
        near = np.linalg.norm(poses[np.maximum(top, 0), :2] - xy, axis=1) <= radius
        correct = (top >= 0) & near
        f1, distance = exact_max_f1(d1, correct)
        accepted = d1 < distance
        tp = int((accepted & correct).sum())
        finite = np.isfinite(d1)
        # one class only: no logistic to fit; the score stays, the threshold alone applies
        with contextlib.suppress(PlaceDatabaseError):
            self.calibration = ScoreCalibration.fit(d1[finite], correct[finite])
        self.threshold = Threshold(
            distance=float(distance),
            f1=float(f1),
            precision=tp / max(int(accepted.sum()), 1),
            recall=tp / max(int(correct.sum()), 1),
            queries=int(len(rows)),
            source=source,
        )
        return self.threshold

    def save(self, path: str | Path) -> Path:
        """Write the database folder atomically (a temporary sibling renamed into place)."""
        import faiss

        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        try:
            np.save(tmp / DESCRIPTORS_FILE, self.descriptors, allow_pickle=False)
            if self._index is not None:
                faiss.write_index(self._index, str(tmp / INDEX_FILE))
            meta = {
                "format": "mpr-place-database",
                "version": FORMAT_VERSION,
                "dim": self.dim,
                "index": self.index_kind,
                "retriever": self.retriever_config,
                "recipe": self.recipe_name,
                "model": self.model_source,
                "session": self.session,
                "calibration": vars(self.calibration),
                "threshold": self.threshold.as_dict() if self.threshold else None,
                "entries": [
                    {"id": i, "stamp": s, "pose": list(p) if p is not None else None}
                    for i, s, p in zip(
                        self._entries.ids, self._entries.stamps, self._entries.poses, strict=True
                    )
                ],
            }
            (tmp / META_FILE).write_text(json.dumps(meta, indent=1) + "\n")
            if out.exists():
                old = out.with_name(f".{out.name}.old")
                shutil.rmtree(old, ignore_errors=True)
                os.replace(out, old)
                os.replace(tmp, out)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return out

    @classmethod
    def load(cls, path: str | Path, model: Any = None) -> PlaceDatabase:
        """Read a database folder written by :meth:`save` (no pickle anywhere)."""
        import faiss

        folder = Path(path)
        meta_path = folder / META_FILE
        if not meta_path.is_file():
            raise PlaceDatabaseError(f"{folder}: not a place database (no {META_FILE})")
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise PlaceDatabaseError(f"{meta_path}: unreadable ({exc})") from None
        if meta.get("format") != "mpr-place-database" or meta.get("version") != FORMAT_VERSION:
            raise PlaceDatabaseError(
                f"{meta_path}: format {meta.get('format')!r} version {meta.get('version')!r}; "
                f"expected mpr-place-database version {FORMAT_VERSION}"
            )
        try:
            descriptors = np.load(folder / DESCRIPTORS_FILE, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise PlaceDatabaseError(f"{folder / DESCRIPTORS_FILE}: unreadable ({exc})") from None
        entries = meta.get("entries", [])
        if descriptors.ndim != 2 or len(descriptors) != len(entries):
            raise PlaceDatabaseError(
                f"{folder}: {len(entries)} entries in {META_FILE} but descriptors of shape "
                f"{descriptors.shape}"
            )
        retriever = meta.get("retriever")
        if retriever is None:  # written before databases recorded their retriever
            index = meta.get("index", "flat")
            if index not in INDEX_KINDS:
                raise PlaceDatabaseError(
                    f"{meta_path}: unknown index {index!r}; valid: {', '.join(INDEX_KINDS)}"
                )
            retriever = retriever_config(index)
        if not isinstance(retriever, Mapping) or "name" not in retriever:
            raise PlaceDatabaseError(
                f"{meta_path}: 'retriever' must be a config with a 'name', got {retriever!r}"
            )
        try:
            db = cls(
                model=model,
                dim=meta.get("dim"),
                retriever=retriever,
                calibration=ScoreCalibration(**meta.get("calibration", {})),
            )
        except MprError as exc:
            raise PlaceDatabaseError(f"{meta_path}: {exc}") from None
        db.recipe_name = meta.get("recipe")
        db.model_source = meta.get("model")
        db.session = meta.get("session")
        if meta.get("threshold"):
            try:
                db.threshold = Threshold(**meta["threshold"])
            except TypeError as exc:
                raise PlaceDatabaseError(f"{meta_path}: bad 'threshold' entry ({exc})") from None
        index_path = folder / INDEX_FILE
        if len(entries) and db._retriever is None:
            db._index = (
                faiss.read_index(str(index_path))
                if index_path.is_file()
                else _new_index(db.index_kind, int(descriptors.shape[1]))
            )
            if not index_path.is_file():
                db._index.add(np.ascontiguousarray(descriptors, dtype=np.float32))
            if db._index.ntotal != len(entries):
                raise PlaceDatabaseError(
                    f"{index_path}: index holds {db._index.ntotal} entries, {META_FILE} "
                    f"{len(entries)}"
                )
        if len(entries):
            db._blocks = [np.ascontiguousarray(descriptors, dtype=np.float32)]
        for e in entries:
            db._entries.ids.append(str(e["id"]))
            db._entries.stamps.append(e.get("stamp"))
            pose = e.get("pose")
            db._entries.poses.append(tuple(pose) if pose is not None else None)
        return db

    def info(self) -> dict[str, Any]:
        """What ``mpr index info`` prints."""
        stamps = [s for s in self._entries.stamps if s is not None]
        return {
            "entries": len(self),
            "dim": self.dim,
            "index": self.index_kind,
            "retriever": self.retriever_config,
            "recipe": self.recipe_name,
            "model": self.model_source,
            "session": self.session,
            "bytes_per_entry": 4 * int(self.dim or 0),
            "time_span_s": (max(stamps) - min(stamps)) if stamps else None,
            "calibration": vars(self.calibration),
            "threshold": self.threshold.as_dict() if self.threshold else None,
            "match_threshold": self.match_threshold,
        }
