"""Place databases from dataset sessions, and queries of a session against a database.

A *session* is one role of one dataset config of a recipe: ``split`` is a label of
``data.test`` (or ``train`` for ``data.train``) and ``part`` a split role (``database``,
``test_query``, ``train_query``, ``val_query``; ``queries`` means ``test_query``). Frames are
described in chunks of ``chunk`` frames (``mpr.inference.compute_descriptors``, ``batch_size``
images at a time, exactly as ``mpr eval`` does), so a session larger than memory is indexed
chunk by chunk: only descriptors are kept.

:func:`query_session` matches every frame of a session against a database. With
``exclude_recent_s`` it is the loop-closure mode: a scan is matched only against entries at
least that much older than itself, so a database built from the same session answers "have
I been here before". Each query's top-1 is *accepted* when its distance is below the
database's match threshold (``PlaceDatabase.calibrate`` chooses it on validation queries as
the max-F1 distance) and *correct* when its pose is within ``radius`` metres; a query is a
*revisit* when some entry it may be matched to lies within ``radius``. Precision = correct
accepted / accepted, recall = correct accepted / revisits, AR@1 = correct top-1 / revisits
(the ``ar1`` of ``mpr eval`` without an exclusion window).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import RecipeError
from .placedb import Match, PlaceDatabase, Threshold

if TYPE_CHECKING:  # pragma: no cover
    from .api import PlaceModel
    from .data.pipeline import DataPipeline
    from .data.split import SplitFrame
    from .spec import Component, RunSpec

Progress = Callable[[int, int], None]

#: Short names of split roles accepted as ``part``.
PART_ALIASES: dict[str, str] = {
    "queries": "test_query",
    "test": "test_query",
    "train": "train_query",
    "val": "val_query",
    "validation": "val_query",
}
#: Frames described per chunk (descriptors of one chunk are added before the next is read).
DEFAULT_CHUNK = 1024


def dataset_configs(spec: RunSpec) -> dict[str, Component]:
    """{label: dataset config}: ``data.test`` labels, then ``train`` for ``data.train``."""
    out = dict(spec.data.test)
    if spec.data.train is not None and "train" not in out:
        out["train"] = spec.data.train
    return out


def role_name(part: str) -> str:
    """A split role from a ``part`` name or alias."""
    from .data.split import ROLES

    role = PART_ALIASES.get(part, part)
    if role not in ROLES:
        valid = ", ".join([*ROLES, *PART_ALIASES])
        raise RecipeError(f"--part '{part}' is not a split role; valid: {valid}")
    return role


@dataclass
class Session:
    """The frames of one role of one dataset config, with the pipeline that renders them."""

    split: str
    role: str
    pipeline: DataPipeline
    frames: list[SplitFrame]

    @property
    def name(self) -> str:
        return f"{self.split}:{self.role}"

    @property
    def ids(self) -> list[str]:
        return [f.id for f in self.frames]

    @property
    def positions(self) -> np.ndarray:
        return np.array([(f.x, f.y) for f in self.frames], dtype=np.float64).reshape(-1, 2)

    @property
    def stamps(self) -> list[float]:
        return [float(f.timestamp) for f in self.frames]

    def describe(self) -> dict[str, Any]:
        """What a database keeps about the session it was built from."""
        return {
            "split": self.split,
            "part": self.role,
            "frames": len(self.frames),
            "dataset": dict(self.pipeline.dataset_config),
        }


def open_session(
    spec: RunSpec, split: str | None = None, part: str = "database", cache_dir: Any = None
) -> Session:
    """The session ``part`` of ``split`` (default: the first ``data.test`` label, else
    ``train``) of the spec's data section."""
    from .data.pipeline import DataPipeline

    configs = dataset_configs(spec)
    if not configs:
        raise RecipeError("the recipe has no data.test or data.train dataset to read a session of")
    label = split if split is not None else next(iter(configs))
    if label not in configs:
        raise RecipeError(
            f"--split '{label}' is not a dataset of the recipe; valid: {', '.join(configs)} "
            "(data.test labels, and train for data.train)"
        )
    role = role_name(part)
    pipeline = DataPipeline(spec, configs[label].to_mapping(), cache_dir=cache_dir)
    frames = list(pipeline.split.role(role))
    if not frames:
        counts = ", ".join(f"{r} ({n})" for r, n in pipeline.split.counts().items() if n)
        raise RecipeError(
            f"split '{label}' has no {role} frames; it has: {counts or 'no frames at all'}"
        )
    return Session(label, role, pipeline, frames)


def describe_session(
    model: PlaceModel,
    session: Session,
    batch_size: int = 32,
    chunk: int = DEFAULT_CHUNK,
    progress: Progress | None = None,
) -> Iterator[tuple[list[SplitFrame], np.ndarray]]:
    """(frames, N x D descriptors) of the session, ``chunk`` frames at a time."""
    from .inference import compute_descriptors

    if chunk < 1:
        raise RecipeError(f"chunk must be at least 1, got {chunk}")
    total = len(session.frames)
    precision = session_precision(model, session)
    for start in range(0, total, chunk):
        frames = session.frames[start : start + chunk]

        def tick(done: int, _: int, offset: int = start) -> None:
            if progress is not None:
                progress(offset + done, total)

        desc = compute_descriptors(
            model.network,
            session.pipeline,
            [f.id for f in frames],
            batch_size,
            model.device,
            precision,
            progress=tick,
        )
        yield frames, desc


def session_precision(model: PlaceModel, session: Session) -> str:
    """The precision of every chunk of ``session``: the model's, with ``auto`` decided once on
    the session's first frames (so that no two chunks differ)."""
    if model.precision != "auto" or not session.frames:
        return "fp32" if model.precision == "auto" else model.precision
    from .fastpath import CHECK_FRAMES, decide_auto_precision

    sample = session.pipeline.images(session.ids[:CHECK_FRAMES])
    return decide_auto_precision(model.network, model.device, sample).precision


def build_database(
    model: PlaceModel,
    session: Session,
    index: str | None = None,
    batch_size: int = 32,
    chunk: int = DEFAULT_CHUNK,
    progress: Progress | None = None,
) -> PlaceDatabase:
    """A database of every frame of ``session`` (ids, poses and stamps from the split),
    searched by ``faiss_<index>``, or without ``index`` by the retriever ``mpr eval`` uses
    for the model's recipe."""
    db = PlaceDatabase(model, index=index)
    for frames, desc in describe_session(model, session, batch_size, chunk, progress):
        db.add(
            desc,
            pose=[(f.x, f.y, f.yaw) for f in frames],
            stamp=[float(f.timestamp) for f in frames],
            id=[f.id for f in frames],
        )
    db.session = session.describe()
    return db


@dataclass
class QueryResult:
    """One query frame: its matches (nearest first) and how its top-1 compares to the truth."""

    id: str
    stamp: float
    position: tuple[float, float]
    matches: list[Match]
    revisit: bool  # some entry it may be matched to is within the radius
    correct: bool  # its top-1 is within the radius

    @property
    def top(self) -> Match | None:
        return self.matches[0] if self.matches else None

    @property
    def loop(self) -> bool:
        """Is the top-1 accepted (a detected loop closure / place match)?"""
        return self.top is not None and self.top.accepted

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "stamp": self.stamp,
            "position": list(self.position),
            "revisit": self.revisit,
            "correct": self.correct,
            "loop": self.loop,
            "matches": [m.as_dict() for m in self.matches],
        }


@dataclass
class QueryReport:
    """Every query of a session and the summary metrics."""

    session: str
    radius: float
    exclude_recent_s: float
    threshold: float
    threshold_source: str
    results: list[QueryResult] = field(default_factory=list)

    @property
    def loops(self) -> list[QueryResult]:
        return [r for r in self.results if r.loop]

    def metrics(self) -> dict[str, float | None]:
        """queries, revisits, loops (accepted matches), true loops, precision, recall and
        AR@1 (percent); None where undefined (no accepted match, no revisit)."""
        revisits = sum(r.revisit for r in self.results)
        loops = self.loops
        true = sum(r.correct for r in loops)
        answered = sum(r.correct for r in self.results if r.revisit)
        return {
            "queries": len(self.results),
            "revisits": revisits,
            "loops": len(loops),
            "true_loops": true,
            "precision": true / len(loops) if loops else None,
            "recall": true / revisits if revisits else None,
            "ar1": 100.0 * answered / revisits if revisits else None,
        }

    def as_dict(self) -> dict[str, Any]:
        return {
            "session": self.session,
            "radius": self.radius,
            "exclude_recent_s": self.exclude_recent_s,
            "threshold": {"distance": self.threshold, "source": self.threshold_source},
            "metrics": self.metrics(),
            "loops": [
                {
                    "id": r.id,
                    "match": r.top.id,
                    "distance": r.top.distance,
                    "score": r.top.score,
                    "correct": r.correct,
                }
                for r in self.loops
                if r.top is not None
            ],
            "queries": [r.as_dict() for r in self.results],
        }


def revisits(
    db: PlaceDatabase,
    positions: np.ndarray,
    stamps: Sequence[float] | None,
    radius: float,
    exclude_recent_s: float = 0.0,
) -> np.ndarray:
    """Per query: does an entry it may be matched to (outside the exclusion window) lie
    within ``radius`` metres? Entries without a pose never count."""
    from scipy.spatial import cKDTree

    xy = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    posed = [i for i, p in enumerate(db._entries.poses) if p is not None]
    if not posed or not len(xy):
        return np.zeros(len(xy), dtype=bool)
    db_xy = np.array([db._entries.poses[i][:2] for i in posed])  # type: ignore[index]
    db_t = np.array(
        [np.inf if db._entries.stamps[i] is None else db._entries.stamps[i] for i in posed]
    )
    near = cKDTree(db_xy).query_ball_point(xy, radius)
    if stamps is None or exclude_recent_s <= 0:
        return np.array([len(n) > 0 for n in near], dtype=bool)
    limits = np.asarray(stamps, dtype=np.float64) - exclude_recent_s
    return np.array(
        [
            bool(len(n)) and bool(np.any(~np.isfinite(db_t[n]) | (db_t[n] <= lim)))
            for n, lim in zip(near, limits, strict=True)
        ],
        dtype=bool,
    )


def query_session(
    db: PlaceDatabase,
    model: PlaceModel,
    session: Session,
    k: int = 5,
    radius: float | None = None,
    exclude_recent_s: float = 0.0,
    batch_size: int = 32,
    chunk: int = DEFAULT_CHUNK,
    progress: Progress | None = None,
) -> QueryReport:
    """Match every frame of ``session`` against ``db`` (see the module docstring);
    ``radius`` defaults to the recipe's ``data.test_radius``."""
    radius = float(model.spec.data.settings.test_radius if radius is None else radius)
    threshold = db.threshold
    report = QueryReport(
        session.name,
        radius,
        float(exclude_recent_s),
        db.match_threshold,
        threshold.source if isinstance(threshold, Threshold) else "score 0.5 (not calibrated)",
    )
    for frames, desc in describe_session(model, session, batch_size, chunk, progress):
        stamps = [float(f.timestamp) for f in frames]
        xy = np.array([(f.x, f.y) for f in frames], dtype=np.float64).reshape(-1, 2)
        found = db.query_batch(desc, k, stamps, exclude_recent_s)
        seen = revisits(db, xy, stamps, radius, exclude_recent_s)
        for f, matches, rev, p in zip(frames, found, seen, xy, strict=True):
            top = matches[0] if matches else None
            ok = (
                top is not None
                and top.pose is not None
                and bool(np.hypot(top.pose[0] - p[0], top.pose[1] - p[1]) <= radius)
            )
            report.results.append(
                QueryResult(
                    f.id,
                    float(f.timestamp),
                    (float(p[0]), float(p[1])),
                    matches,
                    bool(rev),
                    ok,
                )
            )
    return report


def calibrate_on_session(
    db: PlaceDatabase,
    model: PlaceModel,
    session: Session,
    radius: float | None = None,
    exclude_recent_s: float = 0.0,
    batch_size: int = 32,
    chunk: int = DEFAULT_CHUNK,
    progress: Progress | None = None,
) -> Threshold:
    """Choose ``db``'s match threshold on the frames of a validation session
    (``PlaceDatabase.calibrate``)."""
    radius = float(model.spec.data.settings.test_radius if radius is None else radius)
    parts = list(describe_session(model, session, batch_size, chunk, progress))
    desc = np.concatenate([d for _, d in parts]) if parts else np.zeros((0, db.dim or 0))
    return db.calibrate(
        desc,
        session.positions,
        radius,
        stamps=session.stamps,
        exclude_recent_s=exclude_recent_s,
        source=session.name,
    )
