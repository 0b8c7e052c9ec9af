"""``mpr data prepare``: render every split frame of a pipeline into the cache, in parallel.

Each frame is loaded once and rendered for every cache entry that lacks it. Workers (forked
processes) write their rows straight into ``images.npy``; the parent fsyncs the arrays and
only then appends the finished rows to each entry's journal, every ``FLUSH_SECONDS`` and at
the end. A prepare that is killed loses at most the rows rendered since the last flush, and a
rerun renders exactly the rows that are missing or whose source files changed.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import DatasetError, MprError
from .cache import CacheEntry, Stamp, encode_image, stamp_sources

if TYPE_CHECKING:  # pragma: no cover
    from .pipeline import DataPipeline

FLUSH_SECONDS = 1.0
#: Tasks kept in flight per worker (bounds memory and keeps interrupts responsive).
IN_FLIGHT_PER_WORKER = 8


@dataclass
class PrepareReport:
    """What one prepare did."""

    frames: int = 0  # frames of the split
    rendered: int = 0  # frames loaded and rendered now
    reused: int = 0  # frames already prepared and current
    entries: list[str] = field(default_factory=list)  # entry directories
    failed: list[tuple[str, str]] = field(default_factory=list)  # (frame id, error)
    seconds: float = 0.0
    workers: int = 0

    @property
    def frames_per_second(self) -> float:
        """Rendering throughput (frames rendered per second of wall time)."""
        return self.rendered / self.seconds if self.seconds > 0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "rendered": self.rendered,
            "reused": self.reused,
            "failed": [list(f) for f in self.failed],
            "seconds": round(self.seconds, 3),
            "frames_per_second": round(self.frames_per_second, 2),
            "workers": self.workers,
            "entries": self.entries,
        }


@dataclass
class _Job:
    """One cache entry to fill and the recipe sensor that renders it."""

    entry: CacheEntry
    sensor: str


# State of a worker process (set by ``_init_worker``; the parent uses it for workers <= 1).
_STATE: dict[str, Any] = {}


def _init_worker(pipeline: DataPipeline, jobs: list[_Job], single_thread: bool = False) -> None:
    if single_thread:  # one process per core: no thread oversubscription inside each
        torch = sys.modules.get("torch")
        if torch is not None:
            torch.set_num_threads(1)
    _STATE["pipeline"] = pipeline
    _STATE["jobs"] = jobs
    _STATE["fds"] = [os.open(j.entry.images_path, os.O_RDWR) for j in jobs]
    _STATE["offsets"] = [j.entry.data_offset() for j in jobs]


def _close_worker() -> None:
    for fd in _STATE.pop("fds", []):
        os.close(fd)
    _STATE.clear()


def _render_row(row: int, job_ids: Sequence[int]) -> tuple[int, Sequence[int], list[Stamp], str]:
    """Load frame ``row``, render and write it for each job; ('' or the error message)."""
    pipeline: DataPipeline = _STATE["pipeline"]
    jobs: list[_Job] = _STATE["jobs"]
    fid = pipeline.ids[row]
    try:
        frame = pipeline.load_frame(fid)
        for j in job_ids:
            job = jobs[j]
            image = pipeline.render_sensor(job.sensor, frame)
            encoded = encode_image(image, job.entry.dtype, f"{job.entry.path} frame '{fid}'")
            job.entry.write_row(_STATE["fds"][j], _STATE["offsets"][j], row, encoded)
    except MprError as exc:
        return row, job_ids, [], str(exc)
    return row, job_ids, stamp_sources(frame.sources), ""


def _start_method() -> str:
    """fork where available: workers inherit the registries and the pipeline unpickled."""
    methods = multiprocessing.get_all_start_methods()
    return "fork" if "fork" in methods else "spawn"


class _Journal:
    """Finished rows waiting for the next fsync + journal append."""

    def __init__(self, jobs: list[_Job]) -> None:
        self.jobs = jobs
        self.pending: list[list[tuple[int, list[Stamp]]]] = [[] for _ in jobs]
        self.last = time.monotonic()

    def add(self, row: int, job_ids: Sequence[int], stamps: list[Stamp]) -> None:
        for j in job_ids:
            self.pending[j].append((row, stamps))

    def flush(self, force: bool = False) -> None:
        if not force and time.monotonic() - self.last < FLUSH_SECONDS:
            return
        for job, rows in zip(self.jobs, self.pending, strict=True):
            if rows:
                job.entry.sync_images()  # the rows' data reaches the disk first
                job.entry.append_journal(rows)
                rows.clear()
        self.last = time.monotonic()


def prepare_pipeline(
    pipeline: DataPipeline,
    workers: int,
    progress: Callable[[int, int], None] | None = None,
) -> PrepareReport:
    """Fill the cache entries of every recipe sensor for every frame of the split.

    ``workers`` <= 1 renders in this process. ``progress(done, total)`` is called as frames
    finish (reused frames count as done from the start). Frames whose loading fails with an
    ``MprError`` are listed in the report and raised as one ``DatasetError`` at the end, after
    every other frame was prepared.
    """
    start = time.monotonic()
    ids = pipeline.ids
    jobs: list[_Job] = []
    by_path: dict[str, int] = {}
    for sensor in pipeline.representations:
        path = pipeline.entry_path(sensor)
        if str(path) in by_path:
            continue  # two recipe sensors sharing one source and representation
        entry = CacheEntry.open_or_create(path, ids, pipeline.entry_key(sensor))
        assert entry is not None
        by_path[str(path)] = len(jobs)
        jobs.append(_Job(entry, sensor))
    valid = [job.entry.valid_rows(refresh=True) for job in jobs]
    missing = ~np.stack(valid) if jobs else np.zeros((0, len(ids)), dtype=bool)
    tasks = [
        (int(row), np.flatnonzero(missing[:, row]).tolist())
        for row in np.flatnonzero(missing.any(axis=0))
    ]
    report = PrepareReport(
        frames=len(ids),
        reused=len(ids) - len(tasks),
        entries=[str(j.entry.path) for j in jobs],
        workers=max(1, workers),
    )
    total = len(ids)
    done = report.reused
    if progress is not None:
        progress(done, total)
    journal = _Journal(jobs)

    def finished(result: tuple[int, Sequence[int], list[Stamp], str]) -> None:
        nonlocal done
        row, job_ids, stamps, error = result
        if error:
            report.failed.append((ids[row], error))
        else:
            journal.add(row, job_ids, stamps)
            report.rendered += 1
        done += 1
        if progress is not None:
            progress(done, total)
        journal.flush()

    try:
        if workers <= 1 or len(tasks) <= 1:
            _init_worker(pipeline, jobs)
            try:
                for row, js in tasks:
                    finished(_render_row(row, js))
            finally:
                _close_worker()
        else:
            _run_pool(pipeline, jobs, tasks, workers, finished)
    finally:
        journal.flush(force=True)  # also on Ctrl-C: what finished stays done
    for job in jobs:
        job.entry.compact_journal()
    report.seconds = time.monotonic() - start
    if report.failed:
        fid, error = report.failed[0]
        raise DatasetError(
            pipeline.folder,
            f"{len(report.failed)} of {len(ids)} frames could not be prepared "
            f"(the others are cached); first: frame '{fid}': {error}",
        )
    return report


def _run_pool(
    pipeline: DataPipeline,
    jobs: list[_Job],
    tasks: list[tuple[int, list[int]]],
    workers: int,
    finished: Callable[[tuple[int, Sequence[int], list[Stamp], str]], None],
) -> None:
    ctx = multiprocessing.get_context(_start_method())
    limit = workers * IN_FLIGHT_PER_WORKER
    queue = iter(tasks)
    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(pipeline, jobs, True),
    ) as pool:
        running: set[Future[Any]] = set()
        try:
            while True:
                for row, js in queue:
                    running.add(pool.submit(_render_row, row, js))
                    if len(running) >= limit:
                        break
                if not running:
                    break
                ready, running = wait(running, return_when=FIRST_COMPLETED)
                for fut in ready:
                    finished(fut.result())
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
