"""``mpr study SUITE --jobs N``: a suite's parts in N worker processes.

A part is what one process must do in order: the rows of one seed that share a training (the
row that trains and the rows evaluated from its checkpoint), or one untrained row. Each part
runs as a one-seed study of its rows (``mpr.study.run_study``) in its own folder under
``<output>/parts/``, started with what the study's ``state.json`` knows of those rows; when it
ends, its trainings and evaluations are copied into the study's state. So a part resumes as a
study does, and an interrupted parallel study continues with or without ``--jobs``.

Every training and evaluation is seeded on its own, so a row's numbers do not depend on the
part or the process that ran it: they equal a serial run's at the same thread count. Parts
are started largest first (trained parts before untrained rows) so that the processes finish
together. The weather views rendered are kept in ``<output>/views/`` (``mpr.view_store``):
each sensor's image of a query under a weather model and seed is rendered once, by whichever
process needs it first, and read by the others and by a resumed study. A worker also keeps
its views in memory for the parts it runs next (``mpr.views.remembered_views``) and the
descriptors it computed (``mpr.evaluation.descriptor_memo``: the rows of a part, which share
one training, compute each once). A worker leaves the terminal's process group: Ctrl-C
reaches the main process, which passes it on once to every worker, so each training stops at
its next step with its checkpoint saved.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import MprError
from .spec import RunSpec
from .view_store import VIEWS_DIR

PARTS_DIR = "parts"


@dataclass(frozen=True)
class Part:
    """Rows of one seed that one process runs in order (``keys``: their run keys)."""

    suite: Any  # mpr.study.Suite restricted to the rows and the seed
    seed: int
    keys: tuple[str, ...]
    cost: int  # for the order of dispatch only: larger first

    @property
    def name(self) -> str:
        return f"seed{self.seed}-{self.keys[0].split('/')[0]}"


def study_parts(suite: Any, specs: Mapping[str, RunSpec],
                trains_as: Mapping[str, str]) -> list[Part]:
    """The suite's parts: per seed, the rows with one training fingerprint (``trains_as``:
    each run key's) together, untrained rows alone, in the suite's order."""
    from .study import run_key

    groups: dict[tuple[Any, ...], list[Any]] = {}
    for seed in suite.seeds:
        for item in suite.recipes:
            key = run_key(item.label, seed)
            group = (seed, "untrained", item.label) if item.untrained else (
                seed, trains_as[key])
            groups.setdefault(group, []).append(item)
    parts = []
    for (seed, *_), items in groups.items():
        spec = specs[run_key(items[0].label, seed)]
        trains = not items[0].untrained
        # a training costs far more than an evaluation; a fused model more than one sensor's
        cost = (10 * len(spec.used_sensors) if trains else 0) + len(items)
        part_suite = dataclasses.replace(suite, recipes=tuple(items), seeds=(seed,),
                                         synthesize=None)
        parts.append(Part(part_suite, seed, tuple(run_key(i.label, seed) for i in items), cost))
    return parts


def _part_state(output: Path, part: Part, state: Any) -> Path:
    """The part's folder, its state holding every entry the study's state has of its rows
    (entries only the part has are kept: a study killed before it could copy them)."""
    from .study import StudyState

    folder = output / PARTS_DIR / part.name
    folder.mkdir(parents=True, exist_ok=True)
    own = StudyState.open(folder, state.suite)
    for key in part.keys:
        for mine, theirs in ((own.trainings, state.trainings),
                             (own.evaluations, state.evaluations), (own.started, state.started)):
            if key in theirs:
                mine[key] = theirs[key]
    own.save()
    return folder


def _merge(state: Any, output: Path, part: Part) -> None:
    """Copy the part's entries of its rows into the study's state (not saved)."""
    from .study import STATE_FILE

    path = output / PARTS_DIR / part.name / STATE_FILE
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return  # the part did not start: the study's state has all there is
    for name in ("trainings", "evaluations", "started"):
        found, into = doc.get(name, {}), getattr(state, name)
        for key in part.keys:
            if key in found:
                into[key] = found[key]
            else:
                into.pop(key, None)


# ---- the worker processes ------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _start_worker(threads: int, views: str, pids: Any) -> None:
    """A worker's set-up: its pid told through ``pids`` (a queue), its thread count, its own
    process group, one views memo (on disk in ``views``, shared with the other workers) and
    one descriptors memo; SIGINT stops the part it runs and is ignored between parts."""
    import signal

    pids.put(os.getpid())
    signal.signal(signal.SIGINT, _on_sigint)
    os.environ["OMP_NUM_THREADS"] = str(threads)  # the training's loader processes too
    import torch

    torch.set_num_threads(threads)
    if hasattr(os, "setpgid"):
        with contextlib.suppress(OSError):
            os.setpgid(0, 0)  # Ctrl-C goes to the main process, which passes it on
    from .evaluation.descriptor_memo import remembered_descriptors
    from .views import remembered_views

    memos = contextlib.ExitStack()  # in use for the worker's life
    memos.enter_context(remembered_views(folder=views))
    memos.enter_context(remembered_descriptors())
    _WORKER["memos"] = memos


def _on_sigint(signum: int, frame: Any) -> None:
    """A worker's SIGINT (passed on by the main process): the running part stops as after
    Ctrl-C (a training has its own handler: it stops at its next step); a worker between
    parts ignores it, as dying would break the pool under the parts still running. SIGTERM
    keeps its default: the pool stops its workers with it."""
    if _WORKER.get("busy"):
        raise PartInterrupted(signum)


def _say(tag: str, message: str) -> None:
    print(f"{tag} {message}", flush=True)


class PartInterrupted(KeyboardInterrupt):
    """A worker's part stopped by a signal (``signum``); the study stops as after Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"a part of the study was interrupted by signal {signum}")
        self.signum = int(signum)


def _run_part(suite: Any, folder: Path, tag: str, quiet: bool) -> tuple[str, str]:
    """One part, as a one-seed study in ``folder`` (in a worker process). Returns (outcome,
    detail): ``done``, ``interrupted`` (the signal number) or ``error`` (the message). Nothing
    is raised to the pool: an exception that does not survive pickling breaks it."""
    import functools
    import traceback

    from .errors import MprError
    from .plugins import get_registries
    from .signals import signal_number
    from .study import run_study

    _WORKER["busy"] = True
    try:
        run_study(suite, folder, registries=get_registries(), quiet=quiet,
                  log=functools.partial(_say, tag), render_tables=False)
    except KeyboardInterrupt as exc:
        return "interrupted", str(signal_number(exc))
    except MprError as exc:
        return "error", str(exc)
    except Exception:
        return "error", traceback.format_exc()
    finally:
        _WORKER["busy"] = False
    return "done", ""


class _Workers:
    """The pids of a pool's workers, as each tells them when it starts."""

    def __init__(self, context: Any) -> None:
        self.queue = context.SimpleQueue()
        self.pids: set[int] = set()

    def interrupt(self) -> None:
        """Send SIGINT to every worker started so far (whatever stopped the main process:
        a worker stops its part on SIGINT and ignores it between parts)."""
        import signal

        while not self.queue.empty():
            self.pids.add(int(self.queue.get()))
        for pid in sorted(self.pids):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGINT)


def _ensure_experiment(specs: Mapping[str, RunSpec]) -> None:
    """Create the suite's MLflow experiment before the workers start (not one per worker)."""
    from .tracking import ensure_experiment, resolve_uri

    spec = next(iter(specs.values()))
    if spec.tracking.enabled:
        ensure_experiment(resolve_uri(spec.to_mapping()), spec.experiment)


def run_parts(
    suite: Any,
    output: Path,
    state: Any,
    specs: Mapping[str, RunSpec],
    digests: Mapping[str, str],
    trains_as: Mapping[str, str],
    conditions: Sequence[str],
    *,
    jobs: int,
    threads: int | None,
    quiet: bool,
    log: Any,
) -> tuple[list[str], list[str]]:
    """Run the parts not done yet in ``jobs`` processes; returns (rows trained, rows done
    before). ``state`` (the study's) gets every part's entries, also when one fails or the
    study is interrupted."""
    import multiprocessing

    from .signals import raise_on_sigterm, restore_sigterm
    from .study import RESULTS_FILE, row_complete
    from .study_report import write_csv

    order = list(specs)
    parts = study_parts(suite, specs, trains_as)
    done = {k for k in order if row_complete(k, state, digests[k], conditions)}
    todo = [p for p in parts if not all(k in done for k in p.keys)]
    skipped = [k for k in order if any(k in p.keys for p in parts if p not in todo)]
    if not todo:
        return [], skipped
    threads = threads or int(os.environ.get("OMP_NUM_THREADS") or 0) or max(
        1, (os.cpu_count() or 1) // jobs)
    before = {k: state.trainings.get(k, {}).get("checkpoint") for k in order}
    _ensure_experiment(specs)
    todo.sort(key=lambda p: -p.cost)  # stable: the suite's order among equal costs
    jobs = min(jobs, len(todo))
    log(f"running {len(todo)} parts of the study in {jobs} processes of {threads} "
        f"thread{'s' if threads > 1 else ''} each (folders in {output / PARTS_DIR})")
    context = multiprocessing.get_context("spawn")
    workers = _Workers(context)
    pool = ProcessPoolExecutor(jobs, mp_context=context, initializer=_start_worker,
                               initargs=(threads, str(output / VIEWS_DIR), workers.queue))
    futures: dict[Future[tuple[str, str]], Part] = {}
    finished = 0
    raise_on_sigterm()
    try:
        for n, part in enumerate(todo, 1):
            folder = _part_state(output, part, state)
            tag = f"(part {n}/{len(todo)})"
            futures[pool.submit(_run_part, part.suite, folder, tag, True)] = part
        pending = set(futures)
        while pending:
            ready, pending = wait(pending, return_when="FIRST_COMPLETED")
            for future in ready:
                part = futures[future]
                try:
                    outcome, detail = future.result()
                except BrokenProcessPool as exc:
                    raise MprError(
                        f"a worker process died while running part {part.name} (killed, or "
                        "out of memory?); run the study again to continue where it stopped"
                    ) from exc
                if outcome == "interrupted":
                    raise PartInterrupted(int(detail))
                if outcome == "error":  # a failed part stops the study with its error
                    raise MprError(f"part {part.name} of the study: {detail}")
                _merge(state, output, part)
                state.save()
                write_csv(output / RESULTS_FILE, state.rows(order))
                finished += 1
                log(f"part {part.name} done ({finished}/{len(todo)})")
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt):
            workers.interrupt()
        for future in futures:
            future.cancel()
        _wait_out(pool, list(futures), workers)
        for part in futures.values():
            _merge(state, output, part)
        state.save()
        write_csv(output / RESULTS_FILE, state.rows(order))
        raise
    finally:
        restore_sigterm()
        pool.shutdown(wait=True, cancel_futures=True)
    trained = [k for k in order if state.trainings.get(k, {}).get("trained")
               and not state.trainings[k].get("reused_from")
               and state.trainings[k].get("checkpoint") != before[k]]
    return trained, skipped


def _wait_out(pool: ProcessPoolExecutor, futures: Sequence[Future[Any]],
              workers: _Workers) -> None:
    """Wait for the running parts to end, then for the workers to stop; each further
    interrupt is passed on to them."""
    while True:
        try:
            wait(futures)
            pool.shutdown(wait=True, cancel_futures=True)
            return
        except KeyboardInterrupt:
            workers.interrupt()
