"""``mpr data prepare``: render every split frame of a pipeline into the cache, in parallel.

Each frame is loaded once and rendered for every cache entry that lacks it. Workers (forked
processes) write their rows straight into ``images.npy``; the parent fsyncs the arrays and
only then appends the finished rows to each entry's journal, every ``FLUSH_SECONDS`` and at
the end. A prepare that is killed loses at most the rows rendered since the last flush, and a
rerun renders exactly the rows that are missing or whose source files changed.

A frame whose loading raises ``DatasetError`` is, under the dataset's ``on_error: skip``,
recorded as unreadable in the cache (``mpr.data.cache.record_unreadable``) and left out of
the split from then on; otherwise every such frame is reported in one error at the end.
One prepare at a time fills a dataset's cache (``mpr.data.cache.prepare_lock``).
"""

from __future__ import annotations

import contextlib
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
from ..safeio import DiskFull, free_bytes
from .cache import (
    CacheEntry,
    Stamp,
    UnreadableFrame,
    compact_unreadable,
    encode_image,
    prepare_lock,
    read_unreadable,
    record_unreadable,
    stamp_sources,
    unreadable_frame,
    without_unreadable,
)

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
    #: (frame id, file, problem) of frames left out as unreadable (``on_error: skip``)
    unreadable: list[tuple[str, str, str]] = field(default_factory=list)
    seconds: float = 0.0
    workers: int = 0
    #: seconds spent per stage, summed over the frames rendered now (in every worker): "load"
    #: (read and decode the frame's files), "render.<sensor>" (project/resample), "write"
    #: (encode and write the cache rows)
    stage_seconds: dict[str, float] = field(default_factory=dict)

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
            "unreadable": [list(u) for u in self.unreadable],
            "seconds": round(self.seconds, 3),
            "frames_per_second": round(self.frames_per_second, 2),
            "workers": self.workers,
            "stages": self.stages(),
            "entries": self.entries,
        }

    def stages(self) -> dict[str, dict[str, float]]:
        """{stage: {"seconds": summed over workers, "ms_per_frame": ..., "share": of the
        stages' total}} of the frames rendered now."""
        total = sum(self.stage_seconds.values())
        frames = max(self.rendered, 1)
        return {
            name: {
                "seconds": round(sec, 4),
                "ms_per_frame": round(1000.0 * sec / frames, 3),
                "share": round(sec / total, 4) if total > 0 else 0.0,
            }
            for name, sec in self.stage_seconds.items()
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


@dataclass
class _RowResult:
    """What rendering one frame gave: its stamps, or an error (and, when the frame could not
    be loaded, the failing file and problem)."""

    row: int
    job_ids: Sequence[int]
    stamps: list[Stamp]
    error: str = ""
    unreadable: tuple[str, str] | None = None
    timings: dict[str, float] = field(default_factory=dict)  # seconds per stage


def _render_row(row: int, job_ids: Sequence[int]) -> _RowResult:
    """Load frame ``row``, render and write it for each job."""
    pipeline: DataPipeline = _STATE["pipeline"]
    jobs: list[_Job] = _STATE["jobs"]
    fid = pipeline.ids[row]
    clock = time.perf_counter
    timings: dict[str, float] = {}
    t0 = clock()
    try:
        frame = pipeline.load_frame(fid)
    except DatasetError as exc:
        return _RowResult(row, job_ids, [], str(exc), (exc.path, exc.problem))
    except MprError as exc:
        return _RowResult(row, job_ids, [], str(exc))
    timings["load"] = clock() - t0
    try:
        for j in job_ids:
            job = jobs[j]
            t0 = clock()
            image = pipeline.render_sensor(job.sensor, frame)
            t1 = clock()
            encoded = encode_image(image, job.entry.dtype, f"{job.entry.path} frame '{fid}'")
            job.entry.write_row(_STATE["fds"][j], _STATE["offsets"][j], row, encoded)
            key = f"render.{job.sensor}"
            timings[key] = timings.get(key, 0.0) + (t1 - t0)
            timings["write"] = timings.get("write", 0.0) + (clock() - t1)
    except OSError:
        raise  # a full disk (``DiskFull`` is also an MprError) stops the prepare
    except MprError as exc:
        return _RowResult(row, job_ids, [], str(exc))
    return _RowResult(row, job_ids, stamp_sources(frame.sources), timings=timings)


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


def parse_shard(text: str) -> tuple[int, int]:
    """``I/N`` (0 <= I < N) as (I, N); this job prepares frames I, I + N, I + 2N, ..."""
    index, sep, count = text.partition("/")
    if sep and index.strip().isdigit() and count.strip().isdigit():
        i, n = int(index), int(count)
        if 0 <= i < n:
            return i, n
    raise DatasetError(
        "--shard", f"expected I/N with 0 <= I < N (e.g. 0/4 for the first of 4 jobs), got {text!r}"
    )


def prepare_pipeline(
    pipeline: DataPipeline,
    workers: int,
    progress: Callable[[int, int], None] | None = None,
    shard: tuple[int, int] | None = None,
) -> PrepareReport:
    """Fill the cache entries of every recipe sensor for every frame of the split.

    ``workers`` <= 1 renders in this process. ``progress(done, total)`` is called as frames
    finish (reused frames count as done from the start). A frame whose loading fails with a
    ``DatasetError`` is, when the dataset says ``on_error: skip``, recorded as unreadable and
    left out of ``pipeline.split``; other failures are listed in the report and raised as one
    ``DatasetError`` at the end, after every other frame was prepared. Waits while another
    process prepares the same dataset cache.

    ``shard=(i, n)`` prepares only the frames whose split row is i modulo n, so n jobs fill
    one cache folder together (each takes the cache lock while it writes); once all have
    run, the cache holds the same bytes as after one job preparing every frame.
    """
    skip = getattr(pipeline.dataset, "on_error", None) == "skip"
    with prepare_lock(pipeline.folder):
        report = _prepare_locked(pipeline, workers, progress, skip, shard)
    pipeline.split = without_unreadable(pipeline.split, pipeline.folder)
    if report.failed:
        fid, error = report.failed[0]
        hint = ""
        if hasattr(pipeline.dataset, "on_error") and not skip:
            hint = "; set on_error: skip in the dataset config to leave unreadable frames out"
        raise DatasetError(
            pipeline.folder,
            f"{len(report.failed)} of {len(pipeline.ids)} frames could not be prepared "
            f"(the others are cached); first: frame '{fid}': {error}{hint}",
        )
    return report


def _prepare_locked(
    pipeline: DataPipeline,
    workers: int,
    progress: Callable[[int, int], None] | None,
    skip: bool,
    shard: tuple[int, int] | None = None,
) -> PrepareReport:
    start = time.monotonic()
    ids = pipeline.ids
    folder = pipeline.folder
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
    mine = np.ones(len(ids), dtype=bool)
    if shard is not None:  # this job's rows only: the others count as neither done nor to do
        mine = np.arange(len(ids)) % shard[1] == shard[0]
        missing = missing & mine[None, :]
    todo = {ids[row] for row in np.flatnonzero(missing.any(axis=0))}
    known = {
        fid: rec for fid, rec in (read_unreadable(folder) if skip else {}).items() if fid in todo
    }
    tasks = [
        (int(row), np.flatnonzero(missing[:, row]).tolist())
        for row in np.flatnonzero(missing.any(axis=0))
        if ids[row] not in known  # unreadable and unchanged since: not tried again
    ]
    report = PrepareReport(
        frames=int(mine.sum()),
        reused=int((~missing.any(axis=0) & mine).sum()),
        entries=[str(j.entry.path) for j in jobs],
        workers=max(1, workers),
        unreadable=[(r.id, r.path, r.reason) for r in known.values()],
    )
    total = int(mine.sum())
    done = report.reused + len(known)
    if progress is not None:
        progress(done, total)
    journal = _Journal(jobs)
    found: list[UnreadableFrame] = []
    finished_rows: set[int] = set()

    def finished(result: _RowResult) -> None:
        nonlocal done
        finished_rows.add(result.row)
        if result.unreadable is not None and skip:
            path, problem = result.unreadable
            found.append(unreadable_frame(ids[result.row], path, problem))
            report.unreadable.append((ids[result.row], path, problem))
        elif result.error:
            report.failed.append((ids[result.row], result.error))
        else:
            journal.add(result.row, result.job_ids, result.stamps)
            report.rendered += 1
            for stage, sec in result.timings.items():
                report.stage_seconds[stage] = report.stage_seconds.get(stage, 0.0) + sec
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
    except BaseException as exc:
        # keep what finished (also on Ctrl-C); a failing flush must not hide the cause
        with contextlib.suppress(OSError):
            journal.flush(force=True)
        with contextlib.suppress(OSError):
            record_unreadable(folder, found)
        if isinstance(exc, DiskFull) and exc.needed is None:
            rest = sum(
                sum(jobs[j].entry.row_bytes for j in js)
                for row, js in tasks
                if row not in finished_rows
            )
            raise DiskFull(exc.filename, rest, free_bytes(exc.filename)) from exc
        raise
    journal.flush(force=True)
    record_unreadable(folder, found)
    for job in jobs:
        job.entry.compact_journal()
    compact_unreadable(folder)
    report.seconds = time.monotonic() - start
    return report


def _run_pool(
    pipeline: DataPipeline,
    jobs: list[_Job],
    tasks: list[tuple[int, list[int]]],
    workers: int,
    finished: Callable[[_RowResult], None],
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
