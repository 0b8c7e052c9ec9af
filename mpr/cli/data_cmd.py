"""``mpr data info|prepare``: inspect a recipe's datasets and fill the prepared cache."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.progress import Progress
from rich.table import Table

from .apps import data_app
from .common import RECIPE_ARG, SET_OPT, console, count_columns, reports_errors, write_json

if TYPE_CHECKING:  # pragma: no cover
    from ..spec import RunSpec


def _positives(doc: dict[str, Any], role: str) -> str:
    p = doc["positives"][role]
    if not p["queries"]:
        return "[dim]-[/]"
    text = f"{p['min']} / {p['median']:g} @ {p['radius']:g} m"
    if p["without_positives"]:
        text += f"\n[yellow]{p['without_positives']} without[/]"
    return text


def _print_info(report: dict[str, Any]) -> None:
    """One two-column table per dataset: readable at any terminal width."""
    console.print(f"[bold]datasets of recipe '{report['recipe']}'[/]", highlight=False)
    for d in report["datasets"]:
        f = d["frames"]
        table = Table(
            title=f"[bold cyan]{d['label']}[/] ({d['role']}): {d['dataset']}, split {d['split']}",
            show_header=False,
            title_justify="left",
        )
        table.add_column("what", style="dim")
        table.add_column("value")
        table.add_row("database", str(f["database"]))
        table.add_row(
            "train / val / test queries",
            f"{f['train_query']} / {f['val_query']} / {f['test_query']}",
        )
        table.add_row("skipped", str(d["skipped"]["count"]))
        for role, name in (
            ("train_query", "positives, train queries"),
            ("test_query", "positives, test queries"),
        ):
            table.add_row(f"{name} (min / median)", _positives(d, role))
        for sensor, info in d["sensors"].items():
            used = f" -> {', '.join(info['used_by'])}" if info["used_by"] else " (unused)"
            table.add_row(f"sensor {sensor}", f"{info['kind']}{used}")
        for sensor, frac in d["prepared"].items():
            table.add_row(f"prepared {sensor}", f"{frac:.0%}")
        console.print(table)
    for d in report["datasets"]:
        for reason, count in d["skipped"]["reasons"].items():
            console.print(f"[bold]{d['label']}[/]: skipped {count} x {reason}", highlight=False)
        val = d["positives"]["val_query"]
        if val["without_positives"]:
            console.print(
                f"[bold]{d['label']}[/]: {val['without_positives']} validation queries have no "
                f"database frame within {val['radius']:g} m",
                highlight=False,
            )


@data_app.command("info")
@reports_errors
def info(
    recipe: Path = RECIPE_ARG,
    overrides: list[str] = SET_OPT,
    as_json: bool = typer.Option(False, "--json", help="Print a JSON document instead."),
) -> None:
    """Frames per role, skipped frames, positives per query and sensors of each dataset."""
    from ..data.info import recipe_info
    from ..plugins import get_registries
    from ..validate import load_spec

    report = recipe_info(load_spec(recipe, overrides, get_registries()))
    if as_json:
        write_json(report)
        return
    _print_info(report)


@data_app.command("prepare")
@reports_errors
def prepare(
    recipe: Path = RECIPE_ARG,
    overrides: list[str] = SET_OPT,
    workers: int | None = typer.Option(
        None, "--workers", "-w", help="Render processes (default data.workers; 0 or 1: inline)."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Hide the progress bars."),
    shard: str | None = typer.Option(
        None,
        "--shard",
        help="I/N: prepare only frames I, I+N, ... so N jobs fill one cache together.",
    ),
    as_json: bool = typer.Option(
        False,
        "--json",
        help="Print each dataset's report (frames/s, seconds per stage) as JSON on stdout.",
    ),
) -> None:
    """Render every representation of the recipe for every frame into the cache (resumable)."""
    from ..data.prepare import parse_shard
    from ..plugins import get_registries
    from ..validate import load_spec

    part = parse_shard(shard) if shard is not None else None
    spec = load_spec(recipe, overrides, get_registries())
    document = run_prepare(spec, workers, quiet or as_json, part, lines=not as_json)
    if as_json:
        write_json(document)


def run_prepare(
    spec: RunSpec,
    workers: int | None = None,
    quiet: bool = False,
    shard: tuple[int, int] | None = None,
    lines: bool = True,
) -> dict[str, Any]:
    """Prepare every dataset of a resolved recipe, with progress bars and a summary line
    (``lines``); returns ``{"datasets": {labels: report}, "rendered", "seconds",
    "frames_per_second"}``."""
    from ..data.pipeline import open_recipe_datasets

    labels: dict[int, list[str]] = {}
    pipelines = {}
    for label, _, pipe in open_recipe_datasets(spec):  # checks every dataset first
        labels.setdefault(id(pipe), []).append(label)
        pipelines[id(pipe)] = pipe
    start = time.monotonic()
    rendered = 0
    reports: dict[str, Any] = {}
    with Progress(*count_columns("frames"), console=console, disable=quiet, transient=False) as bar:
        for key, pipe in pipelines.items():
            name = ", ".join(labels[key])
            task = bar.add_task(name, total=len(pipe.ids))
            report = pipe.prepare(
                workers,
                progress=lambda done, total, t=task: bar.update(t, total=total, completed=done),
                shard=shard,
            )
            rendered += report.rendered
            reports[name] = {"folder": str(pipe.folder), **report.as_dict()}
            if not lines:
                continue
            speed = (
                f" ({report.frames_per_second:.1f} frames/s, {report.workers} workers)"
                if report.rendered
                else ""
            )
            unreadable = (
                f", {len(report.unreadable)} unreadable (left out; see mpr data info)"
                if report.unreadable
                else ""
            )
            bar.console.print(
                f"[bold]{name}[/]: {report.frames} frames, {report.rendered} rendered, "
                f"{report.reused} reused{unreadable} in {report.seconds:.1f} s{speed} -> "
                f"{pipe.folder}",
                highlight=False,
            )
    seconds = time.monotonic() - start
    rate = rendered / seconds if seconds > 0 else 0.0
    if lines:
        console.print(
            f"prepared {len(pipelines)} dataset(s): {rendered} frames rendered in "
            f"{seconds:.1f} s = {rate:.1f} frames/s",
            highlight=False,
        )
    return {
        "datasets": reports,
        "rendered": rendered,
        "seconds": round(seconds, 3),
        "frames_per_second": round(rate, 2),
    }
