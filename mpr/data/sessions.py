"""Datasets whose root holds one folder per recording session, tested zero-shot across two."""

from __future__ import annotations

import abc
from collections.abc import Iterable
from pathlib import Path
from typing import Any, ClassVar, Generic, Protocol, TypeVar

from ..components import SkippingDataset
from ..errors import DatasetError, RegistryError
from .split import Split, SplitFrame, zero_shot_roles


class _HasId(Protocol):
    @property
    def id(self) -> str: ...


R = TypeVar("R", bound=_HasId)


def check_session_layout(
    root: Path, sessions: Iterable[str], needed: Iterable[tuple[str, bool]], layout: str
) -> None:
    """Raise ``DatasetError`` (showing ``layout``) unless ``root`` exists and every session
    folder holds each ``(relative path, is a folder)`` of ``needed``."""
    if not root.is_dir():
        raise DatasetError(root, f"dataset root not found; expected layout:\n{layout}")
    needed = tuple(needed)
    for session in sessions:
        for rel, is_dir in needed:
            path = root / session / rel
            if not (path.is_dir() if is_dir else path.is_file()):
                present = sorted(p.name for p in root.iterdir() if p.is_dir())[:10]
                raise DatasetError(
                    path,
                    f"missing {'folder' if is_dir else 'file'} for session '{session}'; "
                    f"expected layout:\n{layout}\nsessions found under the root: "
                    f"{', '.join(present) or 'none'}",
                )


class SessionPairDataset(SkippingDataset, Generic[R]):
    """Zero-shot protocol (test only) over two sessions: database = one session, test queries
    = another, each greedily subsampled at ``greedy_distance``; a query is kept if a database
    frame lies within ``query_radius``.

    Subclasses set ``name`` and ``protocols``, index one session into records with an ``id``
    (``_index_session``), turn a record into a ``SplitFrame`` (``_split_frame``), and set
    ``_checked`` in ``check``.
    """

    #: The dataset's registered name (in errors, split names and split.meta).
    name: ClassVar[str]
    #: Named protocols: protocol -> (database session, query session).
    protocols: ClassVar[dict[str, tuple[str, str]]]
    #: The paper's split sizes (database / test queries) by protocol, copied to split.meta.
    paper_sizes: ClassVar[dict[str, tuple[int, int]]] = {}

    def __init__(
        self,
        root: str,
        split: str,
        on_error: str,
        database_session: str,
        query_session: str,
        greedy_distance: float,
        query_radius: float,
        choices: Iterable[tuple[str, str, tuple[str, ...]]] = (),
    ) -> None:
        """Validates ``split``, ``on_error``, then each ``(setting, value, valid values)`` of
        ``choices``, then that a ``custom`` split names both sessions (``RegistryError``)."""
        self._choice("split", split, (*self.protocols, "custom"))
        self._choice("on_error", on_error, ("raise", "skip"))
        for setting, value, valid in choices:
            self._choice(setting, value, valid)
        db, query = self.protocols.get(split, ("", ""))
        super().__init__(on_error)
        self.root = Path(root)
        self.split_name = split
        self.database_session = database_session or db
        self.query_session = query_session or query
        if not self.database_session or not self.query_session:
            raise RegistryError(
                f"dataset '{self.name}': split 'custom' needs database_session and query_session"
            )
        self.greedy_distance = float(greedy_distance)
        self.query_radius = float(query_radius)
        self._records: dict[str, R] | None = None
        self._by_session: dict[str, list[R]] = {}
        self._checked = False

    def _choice(self, setting: str, value: str, valid: tuple[str, ...]) -> None:
        if value not in valid:
            raise RegistryError(
                f"dataset '{self.name}': {setting} '{value}' is not valid; "
                f"valid: {', '.join(valid)}"
            )

    @property
    def sessions(self) -> tuple[str, str]:
        return (self.database_session, self.query_session)

    @abc.abstractmethod
    def _index_session(self, session: str) -> list[R]:
        """The usable records of one session (bad ones go through ``_fail``)."""

    @abc.abstractmethod
    def _split_frame(self, record: R) -> SplitFrame:
        """A record as a split frame."""

    def _split_meta(self) -> dict[str, Any]:
        """Dataset-specific entries of split.meta (after the common ones)."""
        return {}

    def split(self) -> Split:
        self._index()
        db, queries, no_neighbour = zero_shot_roles(
            [self._split_frame(r) for r in self._by_session[self.database_session]],
            [self._split_frame(r) for r in self._by_session[self.query_session]],
            self.greedy_distance,
            self.query_radius,
        )
        meta = {
            "dataset": self.name,
            "protocol": self.split_name,
            "zero_shot": True,
            "database_session": self.database_session,
            "query_session": self.query_session,
            "greedy_distance": self.greedy_distance,
            "query_radius": self.query_radius,
            "frames_indexed": {s: len(v) for s, v in self._by_session.items()},
            "queries_without_database_neighbour": no_neighbour,
            **self._split_meta(),
        }
        paper = self.paper_sizes.get(self.split_name)
        if paper:
            meta["paper_sizes"] = {"database": paper[0], "test_query": paper[1]}
        return Split(
            name=f"{self.name}-{self.split_name}", database=db, test_query=queries, meta=meta
        )

    def _record(self, frame_id: str, id_form: str) -> R:
        """The record of ``frame_id``; ``DatasetError`` (naming ``id_form``) if unknown."""
        rec = self._index().get(frame_id)
        if rec is None:
            raise DatasetError(self.root, f"unknown frame id '{frame_id}' (expected '{id_form}')")
        return rec

    def _index(self) -> dict[str, R]:
        """Index each distinct session once (checking the root first)."""
        if self._records is not None:
            return self._records
        if not self._checked:
            self.check()
        records: dict[str, R] = {}
        for session in dict.fromkeys(self.sessions):
            rows = self._index_session(session)
            self._by_session[session] = rows
            records.update((r.id, r) for r in rows)
        self._records = records
        return records
