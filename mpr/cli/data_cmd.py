"""``mpr data info|prepare``: inspect a recipe's datasets and fill the prepared cache."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import typer
from rich.progress import Progress
from rich.table import Table

from .apps import data_app
from .common import RECIPE_ARG, SET_OPT, console, count_columns, reports_errors


def _positives(doc: dict[str, Any], role: str) -> str:
    p = doc["positives"][role]
    if not p["queries"]:
        return "[dim]-[/]"
    text = f"{p['min']} / {p['median']:g} @ {p['radius']:g} m"
    if p["without_positives"]:
        text += f"\n[yellow]{p['without_positives']} without[/]"
    return text


def _print_info(report: dict[str, Any]) -> None:
    table = Table(title=f"datasets of recipe '{report['recipe']}'", show_lines=True)
    for col in ("label", "dataset", "database", "train q", "val q", "test q", "skipped"):
        table.add_column(col, justify="left" if col in ("label", "dataset") else "right")
    table.add_column("positives train q\nmin / median")
    table.add_column("positives test q\nmin / median")
    table.add_column("sensors")
    table.add_column("prepared")
    for d in report["datasets"]:
        f = d["frames"]
        sensors = "\n".join(
            f"{name} ({s['kind']})" + (f" -> {', '.join(s['used_by'])}" if s["used_by"] else "")
            for name, s in d["sensors"].items()
        )
        prepared = "\n".join(f"{s}: {frac:.0%}" for s, frac in d["prepared"].items())
        table.add_row(
            f"[bold cyan]{d['label']}[/] [dim]({d['role']})[/]",
            f"{d['dataset']}\n[dim]{d['split']}[/]",
            str(f["database"]),
            str(f["train_query"]),
            str(f["val_query"]),
            str(f["test_query"]),
            str(d["skipped"]["count"]),
            _positives(d, "train_query"),
            _positives(d, "test_query"),
            sensors,
            prepared or "[dim]-[/]",
        )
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
    from ..recipe import load_recipe

    report = recipe_info(load_recipe(recipe, overrides).data)
    if as_json:
        typer.echo(json.dumps(report, indent=2, default=str))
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
) -> None:
    """Render every representation of the recipe for every frame into the cache (resumable)."""
    from ..recipe import load_recipe

    run_prepare(load_recipe(recipe, overrides).data, workers, quiet)


def run_prepare(data: dict[str, Any], workers: int | None = None, quiet: bool = False) -> None:
    """Prepare every dataset of a resolved recipe, with progress bars and a summary line."""
    from ..data.pipeline import open_recipe_datasets

    labels: dict[int, list[str]] = {}
    pipelines = {}
    for label, _, pipe in open_recipe_datasets(data):  # checks every dataset first
        labels.setdefault(id(pipe), []).append(label)
        pipelines[id(pipe)] = pipe
    start = time.monotonic()
    rendered = 0
    with Progress(*count_columns("frames"), console=console, disable=quiet, transient=False) as bar:
        for key, pipe in pipelines.items():
            name = ", ".join(labels[key])
            task = bar.add_task(name, total=len(pipe.ids))
            report = pipe.prepare(
                workers, progress=lambda done, total, t=task: bar.update(t, completed=done)
            )
            rendered += report.rendered
            speed = (
                f" ({report.frames_per_second:.1f} frames/s, {report.workers} workers)"
                if report.rendered
                else ""
            )
            bar.console.print(
                f"[bold]{name}[/]: {report.frames} frames, {report.rendered} rendered, "
                f"{report.reused} reused in {report.seconds:.1f} s{speed} -> {pipe.folder}",
                highlight=False,
            )
    seconds = time.monotonic() - start
    rate = rendered / seconds if seconds > 0 else 0.0
    console.print(
        f"prepared {len(pipelines)} dataset(s): {rendered} frames rendered in {seconds:.1f} s "
        f"= {rate:.1f} frames/s",
        highlight=False,
    )
