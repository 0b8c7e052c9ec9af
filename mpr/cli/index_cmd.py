"""``mpr index build | query | info``: place databases from dataset sessions.

A session is ``--split LABEL`` (a ``data.test`` label of the model's recipe, or ``train``) and
``--part ROLE`` (``database``, ``test_query`` alias ``queries``, ``train_query``, ``val_query``);
``--set`` points the recipe's datasets at your own drive (``--set data.test.town.root=...``).
"""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import typer
from rich.markup import escape
from rich.table import Table

from ..errors import MprError
from .apps import index_app
from .common import SET_OPT, console, err_console, reports_errors, write_json
from .eval_cmd import progress_bars

SPLIT_OPT = typer.Option(
    None,
    "--split",
    help="Dataset of the recipe: a data.test label, or train (default: the first data.test label).",
)
DEVICE_OPT = typer.Option(None, "--device", help="auto | cpu | cuda[:N] (default: the recipe's).")
PRECISION_OPT = typer.Option(None, "--precision", help="fp32 | bf16 | auto.")
URI_OPT = typer.Option(None, "--tracking-uri", help="MLflow tracking URI for runs:/ models.")
BATCH_OPT = typer.Option(32, "--batch-size", help="Frames per forward pass.")
CHUNK_OPT = typer.Option(1024, "--chunk", help="Frames described before they are added.")
RADIUS_OPT = typer.Option(
    None,
    "--radius",
    help="A match is right within this distance (m; default data.test_radius).",
)
QUIET_OPT = typer.Option(False, "--quiet", "-q", help="No progress bars.")
EXCLUDE_HELP = "Loop-closure mode: ignore entries newer than the query minus this (s)."


@dataclass(frozen=True)
class FrameOptions:
    """The options of the commands that describe a session's frames with a model, in the
    order ``--help`` lists them (see :func:`frame_options`)."""

    overrides: list[str] = field(metadata={"option": SET_OPT})
    batch_size: int = field(metadata={"option": BATCH_OPT})
    chunk: int = field(metadata={"option": CHUNK_OPT})
    device: str | None = field(metadata={"option": DEVICE_OPT})
    precision: str | None = field(metadata={"option": PRECISION_OPT})
    tracking_uri: str | None = field(metadata={"option": URI_OPT})

    def load_model(self, source: str, stored_overrides: list[str] | None = None) -> Any:
        """The model of ``source``, with a database's own ``--set`` overrides first."""
        from ..api import load

        return load(
            source,
            overrides=[*(stored_overrides or []), *self.overrides],
            device=self.device,
            precision=self.precision,
            tracking_uri=self.tracking_uri,
        )


def frame_options(func: Callable[..., None]) -> Callable[..., None]:
    """Give a command the :class:`FrameOptions` options, listed just before its ``as_json``
    one; the command receives them together as its keyword-only ``options`` argument."""
    own = [
        p for p in inspect.signature(func, eval_str=True).parameters.values() if p.name != "options"
    ]
    at = [p.name for p in own].index("as_json")
    kind = inspect.Parameter.POSITIONAL_OR_KEYWORD
    hints = inspect.get_annotations(FrameOptions, eval_str=True)
    shared = [
        inspect.Parameter(f.name, kind, default=f.metadata["option"], annotation=hints[f.name])
        for f in fields(FrameOptions)
    ]

    @functools.wraps(func)
    def command(**kwargs: Any) -> None:
        options = FrameOptions(**{f.name: kwargs.pop(f.name) for f in fields(FrameOptions)})
        func(**kwargs, options=options)

    command.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
        [*own[:at], *shared, *own[at:]], return_annotation=None
    )
    return command


def _session_arg(text: str) -> tuple[str | None, str]:
    """``LABEL:PART`` (or ``LABEL``, part database)."""
    label, _, part = text.partition(":")
    return (label or None), (part or "database")


def _stored_source(source: str) -> str:
    """A model source as kept in the database: files and folders as absolute paths."""
    path = Path(source)
    return str(path.resolve()) if path.exists() else source


@index_app.command("build")
@reports_errors
@frame_options
def build(
    source: str = typer.Argument(
        ...,
        metavar="MODEL",
        help="Checkpoint, run folder, recipe (file or name) or MLflow model URI (runs:/ID/model).",
    ),
    split: str | None = SPLIT_OPT,
    part: str = typer.Option("database", "--part", help="Split role to index."),
    output: Path = typer.Option(Path("map.mprdb"), "--output", "-o", help="Database folder."),
    index: str | None = typer.Option(
        None,
        "--index",
        help="flat (exact) | hnsw (approximate) FAISS search (default: the "
        "recipe's eval.retriever, as mpr eval searches).",
    ),
    calibrate: str | None = typer.Option(
        None,
        "--calibrate",
        metavar="SPLIT:PART",
        help="Validation frames to choose the match threshold on (max F1) and fit the score.",
    ),
    calibrate_map: str | None = typer.Option(
        None,
        "--calibrate-map",
        metavar="SPLIT:PART",
        help="Match the validation frames against a database of this session instead of the "
        "one built (e.g. the validation drive itself, for loop closure).",
    ),
    exclude_recent: float = typer.Option(0.0, "--exclude-recent", help=EXCLUDE_HELP),
    radius: float | None = RADIUS_OPT,
    as_json: bool = typer.Option(False, "--json", help="Print the database info as JSON."),
    quiet: bool = QUIET_OPT,
    *,
    options: FrameOptions,
) -> None:
    """Describe every frame of a dataset session and save them as a place database."""
    from ..indexing import build_database, calibrate_on_session, open_session

    batch_size, chunk = options.batch_size, options.chunk
    model = options.load_model(source)
    session = open_session(model.spec, split, part)
    with progress_bars(quiet or as_json) as bars:
        tick = bars(f"{session.name}") if bars else None  # type: ignore[operator]
        db = build_database(model, session, index, batch_size, chunk, tick)
        if calibrate is not None:
            val = open_session(model.spec, *_session_arg(calibrate))
            against = db
            if calibrate_map is not None:
                ref = open_session(model.spec, *_session_arg(calibrate_map))
                against = build_database(
                    model, ref, index, batch_size, chunk, bars(f"{ref.name}") if bars else None
                )  # type: ignore[operator]
            calibrate_on_session(
                against,
                model,
                val,
                radius,
                exclude_recent,
                batch_size,
                chunk,
                bars(f"{val.name} (validation)") if bars else None,
            )  # type: ignore[operator]
            db.calibration, db.threshold = against.calibration, against.threshold
    db.model_source = _stored_source(source)
    assert db.session is not None
    db.session.update(overrides=list(options.overrides), exclude_recent_s=exclude_recent)
    out = db.save(output)
    if as_json:
        write_json({"path": str(out), **db.info()})
        return
    console.print(
        f"wrote {escape(str(out))}: {len(db)} entries of {db.dim} dimensions "
        f"from {escape(session.name)}",
        highlight=False,
    )
    if db.threshold is not None:
        t = db.threshold
        console.print(
            f"match threshold: distance < {t.distance:.4g} (max F1 {_fmt(t.f1)}, precision "
            f"{_fmt(t.precision)}, recall {_fmt(t.recall)} on {t.queries} queries of "
            f"{escape(t.source)})",
            highlight=False,
        )
    if not model.trained and any(True for _ in model.network.parameters()):
        err_console.print(
            f"[yellow]note:[/] {escape(source)} is a recipe: its initial "
            "(untrained) model was used",
            highlight=False,
        )


def _fmt(value: float | None, digits: int = 3) -> str:
    return "-" if value is None or math.isnan(value) else f"{value:.{digits}f}"


@index_app.command("query")
@reports_errors
@frame_options
def query(
    database: Path = typer.Argument(..., metavar="DATABASE", help="A place database folder."),
    split: str | None = SPLIT_OPT,
    part: str = typer.Option("test_query", "--part", help="Split role to query with."),
    model_source: str | None = typer.Option(
        None,
        "--model",
        help="The model to describe the queries (default: the one that built the database).",
    ),
    k: int = typer.Option(5, "-k", help="Matches per query."),
    exclude_recent: float | None = typer.Option(
        None, "--exclude-recent", help=EXCLUDE_HELP + " Default: the database's."
    ),
    threshold: float | None = typer.Option(
        None,
        "--threshold",
        help="Accept matches closer than this squared distance (default: "
        "the database's validation threshold).",
    ),
    radius: float | None = RADIUS_OPT,
    loops_only: bool = typer.Option(False, "--loops-only", help="List only accepted matches."),
    as_json: bool = typer.Option(False, "--json", help="Print every match as JSON."),
    quiet: bool = QUIET_OPT,
    *,
    options: FrameOptions,
) -> None:
    """Match every frame of a session against a database: per-scan matches and loop closures."""
    from ..indexing import open_session, query_session
    from ..placedb import PlaceDatabase, Threshold

    db = PlaceDatabase.load(database)
    stored = db.session or {}
    source = model_source or db.model_source
    if not source:
        raise MprError(f"{database}: the database does not name its model; give --model")
    model = options.load_model(source, stored.get("overrides", []))
    if db.dim != model.descriptor_dim:
        raise MprError(
            f"{database}: entries have {db.dim} dimensions but {source} gives "
            f"{model.descriptor_dim}; query with the model that built it (--model)"
        )
    if threshold is not None:
        db.threshold = Threshold(threshold, source="--threshold")
    window = float(
        stored.get("exclude_recent_s", 0.0) if exclude_recent is None else exclude_recent
    )
    session = open_session(model.spec, split, part)
    with progress_bars(quiet or as_json) as bars:
        report = query_session(
            db,
            model,
            session,
            k,
            radius,
            window,
            options.batch_size,
            options.chunk,
            bars(session.name) if bars else None,
        )  # type: ignore[operator]
    if as_json:
        write_json({"database": str(database), **report.as_dict()})
        return
    table = Table(title=f"{session.name} against {database}")
    for col in ("query", "top-1", "distance", "score", "loop", "right"):
        table.add_column(col, justify="right" if col in ("distance", "score") else "left")
    for r in report.results:
        if loops_only and not r.loop:
            continue
        top = r.top
        table.add_row(
            r.id,
            top.id if top else "-",
            f"{top.distance:.4f}" if top else "-",
            f"{top.score:.3f}" if top else "-",
            "yes" if r.loop else "",
            "yes" if r.correct else "no" if top else "-",
        )
    console.print(table)
    m = report.metrics()
    console.print(
        f"{m['queries']} queries, {m['revisits']} revisits within {report.radius:g} m"
        f"{f', exclusion window {window:g} s' if window else ''}; {m['loops']} matches "
        f"accepted (distance < {report.threshold:.4g}, {escape(report.threshold_source)}): "
        f"precision {_fmt(m['precision'])}, recall {_fmt(m['recall'])}; AR@1 "
        f"{_fmt(m['ar1'], 1)} %",
        highlight=False,
    )


@index_app.command("info")
@reports_errors
def info(
    database: Path = typer.Argument(..., metavar="DATABASE", help="A place database folder."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Entries, descriptor size, index, model, session, calibration and threshold."""
    from ..placedb import PlaceDatabase

    db = PlaceDatabase.load(database)
    doc = db.info()
    if as_json:
        write_json({"path": str(database), **doc})
        return
    session = doc["session"] or {}
    span = doc["time_span_s"]
    lines = [
        ("entries", str(doc["entries"])),
        ("descriptor", f"{doc['dim']} float32 ({doc['bytes_per_entry']} bytes per entry)"),
        ("index", doc["index"]),
        ("recipe", str(doc["recipe"])),
        ("model", str(doc["model"])),
        ("session", f"{session.get('split')}:{session.get('part')}" if session else "-"),
        ("time span", f"{span:.1f} s" if span is not None else "-"),
        ("exclusion window", f"{session.get('exclude_recent_s', 0.0):g} s"),
        (
            "score",
            "1 / (1 + exp({a:.4g} d + {b:.4g})), fitted on {fitted_on} matches".format(
                **doc["calibration"]
            ),
        ),
        (
            "match threshold",
            f"distance < {doc['match_threshold']:.4g}"
            + (
                f" (max F1 {_fmt(doc['threshold']['f1'])} on {doc['threshold']['source']})"
                if doc["threshold"]
                else " (score 0.5; not calibrated)"
            ),
        ),
    ]
    table = Table(show_header=False, title=str(database))
    table.add_column("key", style="bold")
    table.add_column("value")
    for key, value in lines:
        table.add_row(key, escape(value))
    console.print(table)
