"""``mpr compare [--experiment E] [--metric eval.ar1] [--filter ...] [--csv]``."""

from __future__ import annotations

import csv
import sys

import typer

from .apps import app
from .common import console, reports_errors


def _cell(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1 else f"{value:.2f}"
    return str(value)


@app.command("compare")
@reports_errors
def compare_command(
    experiment: str | None = typer.Option(
        None,
        "--experiment",
        "-e",
        help="Experiment name ('*' = all); default: the one with the most recent run.",
    ),
    metric: str = typer.Option("eval.ar1", "--metric", "-m", help="Sort by this (descending)."),
    filter_string: str = typer.Option(
        "", "--filter", help="MLflow filter, e.g. \"params.train.lr = '5e-05'\"."
    ),
    as_csv: bool = typer.Option(False, "--csv", help="Print CSV instead of a table."),
    tracking_uri: str | None = typer.Option(None, "--tracking-uri", help="MLflow tracking URI."),
) -> None:
    """Runs side by side, sorted by a metric, with only the params that differ."""
    from ..evaluation.compare import compare_runs

    result = compare_runs(experiment, metric, filter_string, tracking_uri)
    if as_csv:
        writer = csv.writer(sys.stdout)
        writer.writerow(result.header())
        for row in result.records():
            writer.writerow(["" if v is None else v for v in row])
        return
    from rich.table import Table

    table = Table(
        title=f"{', '.join(result.experiments)}: {len(result.runs)} run(s) by {metric}",
        show_lines=False,
    )
    for i, name in enumerate(result.header()):
        numeric = 4 <= i < 4 + len(result.metric_columns)
        table.add_column(name, justify="right" if numeric else "left", overflow="fold")
    for row in result.records():
        cells = [_cell(v) for v in row]
        cells[1] = cells[1][:8]
        table.add_row(*cells)
    console.print(table)
    if len(result.runs) > 1 and not result.differing_params:
        console.print("[dim]every run has the same params[/]")
