"""MLflow tracking of one run: params from the resolved recipe, metrics, artifacts, tags.

Where runs go (first that is set wins): the ``uri`` argument, the recipe's ``tracking.uri``,
``$MLFLOW_TRACKING_URI``, then ``sqlite:///mlflow.db`` in the working directory. The
experiment is ``tracking.experiment``, else the recipe's ``name``.

A run never stays RUNNING: leaving the ``with`` block ends it FINISHED, KILLED (Ctrl-C,
SIGTERM) or FAILED (any other exception); an ``atexit`` hook ends runs nobody ended (FINISHED
after a clean exit, KILLED / FAILED after an unhandled interrupt / exception). SIGTERM is turned
into :class:`Terminated` (a ``KeyboardInterrupt``) while a run is open, so clean-up code runs.
A SIGKILL cannot be caught: such a run shows RUNNING until someone ends it. Every run is
tagged with the pid and host of the process that runs it, so :func:`stale_runs` can tell a
RUNNING run whose process has ended, and :func:`notice_stale_runs` (``mpr train``,
``mpr compare``) marks such runs FAILED and says how to resume them.

A new sqlite database is created under a lock (``<db>.lock``): two processes creating one at
once would otherwise race in MLflow's schema migration. Commands that only read runs call
:func:`require_existing` so that a mistyped URI is an error, not a new empty database.

mlflow is imported lazily (only when a run starts) to keep the CLI quick.
"""

from __future__ import annotations

import atexit
import json
import os
import re
import subprocess
import sys
import weakref
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any
from urllib.parse import urlparse

from .errors import MprError
from .recipe import flatten as flatten_recipe
from .safeio import file_lock, host, lock_timeout, pid_alive, process_started
from .settings import plain
from .signals import Terminated, raise_on_sigterm, restore_sigterm  # noqa: F401 (Terminated: API)

if TYPE_CHECKING:  # pragma: no cover
    from mlflow.tracking import MlflowClient

DEFAULT_URI = "sqlite:///mlflow.db"
URI_ENV = "MLFLOW_TRACKING_URI"
STATUSES = ("FINISHED", "FAILED", "KILLED")
PID_TAG = "mpr.pid"
HOST_TAG = "mpr.host"
PROCESS_TAG = "mpr.process_start"
#: Seconds to wait for another process creating the same sqlite database.
CREATE_LOCK_TIMEOUT = 300.0

_KEY_BAD = re.compile(r"[^A-Za-z0-9_\-. /]")


class TrackingError(MprError):
    """The tracking server or store cannot be used."""


def resolve_uri(recipe_data: Mapping[str, Any] | None = None, uri: str | None = None) -> str:
    """The tracking URI: ``uri`` > recipe ``tracking.uri`` > ``$MLFLOW_TRACKING_URI`` > default."""
    if uri:
        return uri
    section = (recipe_data or {}).get("tracking") or {}
    if section.get("uri"):
        return str(section["uri"])
    return os.environ.get(URI_ENV) or DEFAULT_URI


def experiment_name(recipe_data: Mapping[str, Any], experiment: str | None = None) -> str:
    """The experiment: ``experiment`` > recipe ``tracking.experiment`` > recipe ``name``."""
    if experiment:
        return experiment
    section = recipe_data.get("tracking") or {}
    name = section.get("experiment") or recipe_data.get("name")
    if not name:
        raise TrackingError(
            "the recipe has neither 'tracking.experiment' nor 'name'; set one to name the "
            "MLflow experiment"
        )
    return str(name)


def clean_key(key: str) -> str:
    """A key MLflow accepts (letters, digits, ``_ - . /`` and spaces; 250 characters)."""
    from mlflow.utils.validation import MAX_ENTITY_KEY_LENGTH

    return _KEY_BAD.sub("_", key)[:MAX_ENTITY_KEY_LENGTH]


def _param_value(value: Any) -> str:
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value, default=str)
    return str(value)


def flatten(data: Mapping[str, Any]) -> dict[str, str]:
    """Nested recipe sections as dotted keys (``mpr.recipe.flatten``: lists of mappings get
    index keys, ``losses.0.name``) with text values (other lists as JSON)."""
    return {key: _param_value(value) for key, value in flatten_recipe(data).items()}


def recipe_params(recipe_data: Mapping[str, Any]) -> dict[str, str]:
    """The recipe flattened to MLflow params; values longer than MLflow allows are truncated
    (ending in ``...``)."""
    from mlflow.utils.validation import MAX_PARAM_VAL_LENGTH

    limit = int(MAX_PARAM_VAL_LENGTH)
    params: dict[str, str] = {}
    for key, value in flatten(recipe_data).items():
        if len(value) > limit:
            value = value[: limit - 3] + "..."
        params[clean_key(key)] = value
    return params


def git_commit(cwd: str | Path | None = None) -> str | None:
    """``git rev-parse HEAD`` of the working directory, or None outside a repository."""
    try:
        done = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = done.stdout.strip()
    return commit if done.returncode == 0 and commit else None


def version_tags() -> dict[str, str]:
    """mpr version, every loaded plugin's version and the git commit (when known)."""
    from . import __version__
    from .plugins import get_plugin_system

    tags = {"mpr.version": __version__}
    for plugin in get_plugin_system().plugins:
        tags[clean_key(f"mpr.plugin.{plugin.name}")] = plugin.version
    commit = git_commit()
    if commit:
        tags["mpr.git_commit"] = commit
        tags["mlflow.source.git.commit"] = commit
    return tags


def _chunks(items: list[Any], size: int) -> Iterator[list[Any]]:
    for start in range(0, len(items), size):
        yield items[start : start + size]


def _artifact_root(uri: str) -> str | None:
    """For a sqlite store, artifacts go next to the database (``mlartifacts/``) rather than
    into whatever directory the process happens to run in."""
    if not uri.startswith("sqlite:///"):
        return None
    db = Path(uri[len("sqlite:///") :])
    return (db.resolve().parent / "mlartifacts").as_uri()


def sqlite_path(uri: str) -> Path | None:
    """The database file of a ``sqlite:///`` URI (None for other stores or in-memory)."""
    if not uri.startswith("sqlite:///"):
        return None
    name = uri[len("sqlite:///") :].split("?", 1)[0]
    return Path(name) if name and name != ":memory:" else None


def _local_store(uri: str) -> Path | None:
    """The folder of a local file store (``file:`` URI or a plain path), else None."""
    parsed = urlparse(uri)
    if parsed.scheme == "file":
        return Path(parsed.path)
    if parsed.scheme == "" or (len(parsed.scheme) == 1 and uri[1:2] == ":"):  # a path
        return Path(uri)
    return None


def store_exists(uri: str) -> bool:
    """Does ``uri`` name an existing store? (Remote stores are assumed to exist.)"""
    db = sqlite_path(uri)
    if db is not None:
        return db.is_file() and db.stat().st_size > 0
    if uri.startswith("sqlite:"):
        return True  # in memory
    local = _local_store(uri)
    return local is None or local.is_dir()


def require_existing(uri: str) -> None:
    """Raise ``TrackingError`` when ``uri`` names a local store that does not exist, so a
    command that only reads runs never creates an empty database."""
    if store_exists(uri):
        return
    where = sqlite_path(uri) or _local_store(uri)
    kind = "MLflow database" if sqlite_path(uri) is not None else "MLflow store folder"
    raise TrackingError(
        f"{where}: no {kind} there (tracking URI {uri!r}); give the URI of the store your "
        "runs were logged to, e.g. --tracking-uri sqlite:///mlflow.db in the folder you "
        "trained in"
    )


def get_client(uri: str) -> MlflowClient:
    """An MLflow client for ``uri``; a sqlite database (and its folder) is created if needed,
    under a lock so that concurrent processes create it once."""
    from mlflow.tracking import MlflowClient

    db = sqlite_path(uri)
    try:
        if db is None:
            return MlflowClient(tracking_uri=uri)
        db.resolve().parent.mkdir(parents=True, exist_ok=True)
        lock = db.with_name(db.name + ".lock")
        with file_lock(
            lock,
            f"the MLflow database {db}",
            timeout=lock_timeout(CREATE_LOCK_TIMEOUT),
            required=False,
        ):
            return MlflowClient(tracking_uri=uri)  # creates or migrates the schema
    except MprError:
        raise
    except Exception as exc:
        raise TrackingError(f"cannot open MLflow tracking store {uri!r}: {exc}") from exc


def _experiment_id(client: MlflowClient, uri: str, name: str) -> str:
    """The id of the experiment ``name``, created (artifacts beside the store) if missing."""
    exp = client.get_experiment_by_name(name)
    if exp is not None:
        return str(exp.experiment_id)
    return str(client.create_experiment(name, artifact_location=_artifact_root(uri)))


def ensure_experiment(uri: str, name: str) -> str:
    """The id of the experiment ``name`` in the store ``uri``, created if missing (before
    several processes log runs into it, so that they do not race to create it)."""
    client = get_client(uri)
    try:
        return _experiment_id(client, uri, name)
    except Exception as exc:
        raise TrackingError(f"MLflow ({uri}): cannot create experiment {name!r}: {exc}") from exc


class Tracker:
    """One MLflow run as a context manager.

    ``run_id`` resumes an existing run (its params are kept; new keys are added).
    With ``enabled=False`` (or recipe ``tracking.enabled: false``) every method does nothing
    and ``run_id`` is None, so callers need no branches.
    """

    def __init__(
        self,
        recipe_data: Mapping[str, Any],
        *,
        uri: str | None = None,
        experiment: str | None = None,
        run_id: str | None = None,
        run_name: str | None = None,
        enabled: bool = True,
        tags: Mapping[str, str] | None = None,
    ) -> None:
        section = recipe_data.get("tracking") or {}
        self.recipe_data = recipe_data
        self.enabled = bool(enabled and section.get("enabled", True))
        self.uri = resolve_uri(recipe_data, uri)
        self.experiment = experiment_name(recipe_data, experiment) if self.enabled else None
        self.run_id: str | None = run_id
        self.run_name = run_name
        self.extra_tags = dict(tags or {})
        self.status: str | None = None
        self._client: MlflowClient | None = None

    # -- lifecycle -------------------------------------------------------------------------
    @property
    def active(self) -> bool:
        return self._client is not None and self.status is None

    def start(self) -> Tracker:
        """Create (or resume) the run and log the recipe as params, tags and ``recipe.yaml``."""
        if not self.enabled or self.active:
            return self
        client = get_client(self.uri)
        try:
            exp_id = _experiment_id(client, self.uri, str(self.experiment))
            existing: dict[str, str] = {}
            if self.run_id is None:
                run = client.create_run(exp_id, run_name=self.run_name)
                self.run_id = run.info.run_id
            else:
                run = client.get_run(self.run_id)
                existing = dict(run.data.params)
                client.update_run(self.run_id, status="RUNNING")
        except MprError:
            raise
        except Exception as exc:
            raise TrackingError(f"MLflow ({self.uri}): cannot start a run: {exc}") from exc
        self._client = client
        self.status = None
        _register(self)
        params = {k: v for k, v in recipe_params(self.recipe_data).items() if k not in existing}
        self.log_params(params)
        tags = {**version_tags(), **process_tags(), **self.extra_tags}
        if self.recipe_data.get("name"):
            tags.setdefault("mpr.recipe", str(self.recipe_data["name"]))
        self.set_tags(tags)
        self.log_dict(dict(self.recipe_data), "recipe.yaml")
        return self

    def end(self, status: str = "FINISHED") -> None:
        """Mark the run FINISHED, FAILED or KILLED (once; later calls do nothing)."""
        if status not in STATUSES:
            raise ValueError(f"status must be one of {', '.join(STATUSES)}, got {status!r}")
        if not self.active:
            return
        assert self._client is not None and self.run_id is not None
        self.status = status
        _unregister(self)
        self._client.set_terminated(self.run_id, status=status)

    def __enter__(self) -> Tracker:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.end(status_for(exc))

    # -- logging ---------------------------------------------------------------------------
    def _require(self) -> MlflowClient | None:
        if not self.enabled:
            return None
        if not self.active:
            raise TrackingError("the tracker has no open run: use it as a context manager")
        return self._client

    def log_params(self, params: Mapping[str, Any]) -> None:
        """Params in batches of ``MAX_PARAMS_TAGS_PER_BATCH`` (values truncated to the limit)."""
        client = self._require()
        if client is None or not params:
            return
        from mlflow.entities import Param
        from mlflow.utils.validation import MAX_PARAM_VAL_LENGTH, MAX_PARAMS_TAGS_PER_BATCH

        limit = int(MAX_PARAM_VAL_LENGTH)
        items = []
        for k, v in params.items():
            text = _param_value(v)
            if len(text) > limit:
                text = text[: limit - 3] + "..."
            items.append(Param(clean_key(k), text))
        for chunk in _chunks(items, int(MAX_PARAMS_TAGS_PER_BATCH)):
            client.log_batch(self.run_id, params=chunk)

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        """Numeric metrics (non-finite values are logged as MLflow stores them)."""
        client = self._require()
        if client is None or not metrics:
            return
        import time

        from mlflow.entities import Metric
        from mlflow.utils.validation import MAX_METRICS_PER_BATCH

        now = int(time.time() * 1000)
        items = [Metric(clean_key(k), float(v), now, int(step or 0)) for k, v in metrics.items()]
        for chunk in _chunks(items, int(MAX_METRICS_PER_BATCH)):
            client.log_batch(self.run_id, metrics=chunk)

    def set_tag(self, key: str, value: Any) -> None:
        self.set_tags({key: value})

    def set_tags(self, tags: Mapping[str, Any]) -> None:
        client = self._require()
        if client is None or not tags:
            return
        from mlflow.entities import RunTag
        from mlflow.utils.validation import MAX_PARAMS_TAGS_PER_BATCH, MAX_TAG_VAL_LENGTH

        items = [RunTag(clean_key(k), str(v)[: int(MAX_TAG_VAL_LENGTH)]) for k, v in tags.items()]
        for chunk in _chunks(items, int(MAX_PARAMS_TAGS_PER_BATCH)):
            client.log_batch(self.run_id, tags=chunk)

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        """Copy a local file (or directory) into the run's artifacts."""
        client = self._require()
        if client is None:
            return
        path = Path(path)
        if not path.exists():
            raise TrackingError(f"{path}: no such file to log as an artifact")
        if path.is_dir():
            client.log_artifacts(self.run_id, str(path), artifact_path)
        else:
            client.log_artifact(self.run_id, str(path), artifact_path)

    def log_dict(self, data: Mapping[str, Any], artifact_file: str) -> None:
        """A mapping as a JSON or YAML artifact (chosen by the file's extension)."""
        client = self._require()
        if client is None:
            return
        client.log_dict(self.run_id, plain(data), artifact_file)


# -- runs left RUNNING by a process that was killed ---------------------------------------------


def process_tags() -> dict[str, str]:
    """Tags naming the process that runs a run: pid, host and (Linux) its start time."""
    tags = {PID_TAG: str(os.getpid()), HOST_TAG: host()}
    started = process_started(os.getpid())
    if started is not None:
        tags[PROCESS_TAG] = started
    return tags


def _process_gone(tags: Mapping[str, str]) -> int | None:
    """The pid of a run's process when it is known to have ended, else None (no pid tag,
    another host, or still running)."""
    if tags.get(HOST_TAG) != host() or not str(tags.get(PID_TAG, "")).isdigit():
        return None
    pid = int(tags[PID_TAG])
    if not pid_alive(pid):
        return pid
    started = tags.get(PROCESS_TAG)
    if started is not None and process_started(pid) not in (None, started):
        return pid  # the pid now belongs to another process
    return None


@dataclass(frozen=True)
class StaleRun:
    """A run marked RUNNING whose process has ended (killed with SIGKILL, power loss)."""

    run_id: str
    name: str
    experiment: str
    pid: int
    host: str
    training: bool  # a training run (can be resumed with ``mpr train --resume``)


def stale_runs(uri: str, experiment: str | None = None) -> list[StaleRun]:
    """RUNNING runs of ``experiment`` (None or ``"*"``: every experiment) whose process, on
    this host, has ended. A local store that does not exist has none (and is not created)."""
    if not store_exists(uri):
        return []
    client = get_client(uri)
    if experiment in (None, "*"):
        from mlflow.entities import ViewType

        exps = list(client.search_experiments(view_type=ViewType.ACTIVE_ONLY, max_results=1000))
    else:
        found = client.get_experiment_by_name(experiment)
        exps = [found] if found is not None else []
    if not exps:
        return []
    names = {e.experiment_id: e.name for e in exps}
    runs = client.search_runs(
        list(names), filter_string="attributes.status = 'RUNNING'", max_results=1000
    )
    out: list[StaleRun] = []
    for run in runs:
        tags = dict(run.data.tags)
        pid = _process_gone(tags)
        if pid is None:
            continue
        out.append(
            StaleRun(
                run_id=run.info.run_id,
                name=run.info.run_name or "",
                experiment=names.get(run.info.experiment_id, ""),
                pid=pid,
                host=str(tags.get(HOST_TAG)),
                training="mpr.run_dir" in tags,
            )
        )
    return out


def mark_failed(uri: str, run_id: str, reason: str = "") -> None:
    """End ``run_id`` as FAILED (with ``reason`` in the ``mpr.ended`` tag)."""
    client = get_client(uri)
    if reason:
        client.set_tag(run_id, "mpr.ended", reason[:500])
    client.set_terminated(run_id, status="FAILED")


def _stderr_line(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def notice_stale_runs(
    recipe_data: Mapping[str, Any] | None = None,
    *,
    uri: str | None = None,
    experiment: str | None = None,
    exclude: str | None = None,
    say: Callable[[str], None] | None = None,
) -> list[StaleRun]:
    """Mark the stale runs of the store (and experiment) a command uses FAILED, telling
    ``say`` (default: stderr) one line each with how to go on; returns them.

    The store and experiment come from ``uri``/``experiment`` or the recipe, as for a run
    (without a recipe or experiment: every experiment). A run whose id occurs in ``exclude``
    (the ``--resume`` argument) is left alone. Best effort: a store that cannot be read is
    left for the command itself to report."""
    section = (recipe_data or {}).get("tracking") or {}
    if recipe_data is not None and section.get("enabled", True) is False:
        return []
    target = resolve_uri(recipe_data, uri)
    if experiment is None and recipe_data is not None:
        experiment = section.get("experiment") or recipe_data.get("name")
    try:
        found = [r for r in stale_runs(target, experiment) if not (exclude and r.run_id in exclude)]
        for run in found:
            reason = f"process {run.pid} on {run.host} ended without ending the run"
            mark_failed(target, run.run_id, reason)
    except Exception:  # MLflow raises many kinds; the command itself reports them
        return []
    for run in found:
        label = f"{run.run_id} ({run.name})" if run.name else run.run_id
        then = f"; go on with it: mpr train --resume {run.run_id}" if run.training else ""
        (say or _stderr_line)(
            f"run {label} in '{run.experiment}' was left RUNNING by process {run.pid} on "
            f"{run.host}, which has ended: marked it FAILED{then}"
        )
    return found


def status_for(exc: BaseException | None) -> str:
    """FINISHED without an exception (or on ``sys.exit(0)``), KILLED for an interrupt or
    SIGTERM, FAILED otherwise."""
    if exc is None:
        return "FINISHED"
    if isinstance(exc, KeyboardInterrupt):
        return "KILLED"
    if isinstance(exc, SystemExit) and exc.code in (None, 0):
        return "FINISHED"
    return "FAILED"


# -- safety net: atexit, sys.excepthook and SIGTERM -------------------------------------------
_OPEN: weakref.WeakSet[Tracker] = weakref.WeakSet()
_STATE: dict[str, Any] = {"installed": False, "exc": None}


def _register(tracker: Tracker) -> None:
    _OPEN.add(tracker)
    if not _STATE["installed"]:
        _STATE["installed"] = True
        atexit.register(_end_open_runs)
        previous_hook = sys.excepthook

        def hook(exc_type: type[BaseException], exc: BaseException, tb: Any) -> None:
            _STATE["exc"] = exc
            previous_hook(exc_type, exc, tb)

        sys.excepthook = hook
    raise_on_sigterm()


def _unregister(tracker: Tracker) -> None:
    _OPEN.discard(tracker)
    if not _OPEN:
        restore_sigterm()


def _end_open_runs() -> None:
    status = status_for(_STATE["exc"])
    for tracker in list(_OPEN):
        try:
            tracker.end(status)
        except Exception:  # the store may be gone at exit; nothing more can be done
            continue
