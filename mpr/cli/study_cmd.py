"""``mpr study SUITE``: train and evaluate a suite of recipes x seeds x query conditions."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import typer

from ..study import suite_argument, suite_names
from .apps import app
from .common import SET_OPT, console, reports_errors


@app.command("study")
@reports_errors
def study(
    suite: str = typer.Argument(
        ..., metavar="SUITE",
        help=f"A suite YAML file, or a bundled suite ({', '.join(suite_names())}).",
    ),
    output: Path | None = typer.Option(
        None, "--output", "-o",
        help="The study folder (results.csv, tables, figures, state.json); default "
        "studies/<suite name>.",
    ),
    render_only: bool = typer.Option(
        False, "--render-only",
        help="Only re-render the tables and figures from the folder's results.csv.",
    ),
    into: Path | None = typer.Option(
        None, "--into",
        help="Also copy results.csv, the tables and the figures into this folder "
        "(e.g. docs/results).",
    ),
    overrides: list[str] = SET_OPT,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
    jobs: int = typer.Option(
        1, "--jobs", "-j", min=1,
        help="Worker processes running the suite's parts side by side (a seed's rows that "
        "share a training); each gets cores/JOBS threads, or OMP_NUM_THREADS. Rows give the "
        "same numbers as a serial run at that thread count.",
    ),
) -> None:
    """Train every recipe of SUITE with every seed, evaluate each under every condition, log
    all runs into one MLflow experiment (the suite's name) and write results.csv, Markdown
    tables and PNG figures. An interrupted study continues where it stopped when run again."""
    from ..recipe import parse_override
    from ..study import RESULTS_FILE, load_suite
    from ..study_report import read_csv, render

    spec = load_suite(suite)
    if overrides:
        values = dict(spec.values)
        for text in overrides:
            parts, value = parse_override(text)
            values[".".join(parts)] = value
        spec = dataclasses.replace(spec, values=values)
    folder = output or Path("studies") / spec.name
    say = lambda msg: console.print(msg, highlight=False)  # noqa: E731
    if render_only:
        results = folder / RESULTS_FILE
        files = [results, *render(read_csv(results), folder, spec.tables, spec.name,
                                          suite_argument(spec))]
    else:
        from ..plugins import get_registries
        from ..study import run_study
        from .data_cmd import run_prepare
        from .eval_cmd import progress_bars

        done = run_study(
            spec, folder, registries=get_registries(), quiet=quiet, log=say,
            prepare=lambda s: run_prepare(s, None, quiet),
            eval_progress=lambda: progress_bars(quiet), jobs=jobs,
        )
        files = done.files
        say(f"{len(done.trained)} trained, {len(done.skipped)} done before; all runs are in "
            f"the MLflow experiment '{spec.name}': mlflow ui --backend-store-uri "
            f"{done.tracking_uri}")
    for path in files:
        if path.suffix == ".md":
            say(path.read_text(encoding="utf-8"))
    if into is not None:
        into.mkdir(parents=True, exist_ok=True)
        files = [Path(shutil.copy2(path, into / path.name)) for path in files]
    say("wrote " + ", ".join(str(p) for p in files))
