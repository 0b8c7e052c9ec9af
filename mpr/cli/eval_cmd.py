"""``mpr eval RECIPE --checkpoint C [--rotate ...] [--weather ...] [--json] [--set ...]``."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import typer

from ..errors import RecipeError
from .apps import app
from .common import (
    SET_OPT,
    console,
    err_console,
    reports_errors,
    write_json,
)


def parse_angles(text: str | None) -> list[float] | None:
    """``"0,60,120"`` -> ``[0.0, 60.0, 120.0]`` (degrees)."""
    if text is None:
        return None
    try:
        return [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise RecipeError(
            f"--rotate {text!r}: expected comma-separated degrees, e.g. 0,60,120,180,240,300"
        ) from None


@contextlib.contextmanager
def progress_bars(quiet: bool) -> Iterator[object]:
    """A factory of rich progress bars (description -> (done, total) callback), or None."""
    if quiet:
        yield None
        return
    from rich.progress import Progress

    from ..training.progress import eta_columns

    bars = Progress(*eta_columns(), console=err_console, transient=True)

    def factory(description: str):
        task = bars.add_task(description, total=None)

        def update(done: int, total: int) -> None:
            bars.update(task, completed=done, total=total)

        return update

    with bars:
        yield factory


def _evaluate_distributed(spec: Any, evaluate: Any, checkpoint: Path | None,
                          split: list[str], rotate: str | None, weather: list[str],
                          compare_precision: bool, precision: str | None,
                          device: str | None) -> None:
    """Join torchrun's process group; every process but the main one computes its part of
    the descriptors here (no tracking, no output, no printing) and the main one goes on."""
    import tempfile

    from .. import distributed
    from ..devices import resolve_device

    dev = resolve_device(device or spec.run.device)
    distributed.init(spec.train.backend, dev, float(spec.train.dist_timeout_s))
    if distributed.is_main():
        return
    with tempfile.TemporaryDirectory(prefix="mpr-eval-rank") as scratch:
        evaluate(spec, checkpoint=checkpoint, splits=split or None, rotate=parse_angles(rotate),
                 weather=weather or None, compare_precision=compare_precision,
                 precision=precision, device=device, output_dir=scratch, track=False)


@app.command("eval")
@reports_errors
def eval_command(
    recipe: Path = typer.Argument(..., help="Recipe YAML file."),
    checkpoint: Path | None = typer.Option(
        None, "--checkpoint", "-c", help="mpr checkpoint to evaluate (without it: untrained)."
    ),
    overrides: list[str] = SET_OPT,
    split: list[str] = typer.Option([], "--split", help="Only these data.test labels."),
    rotate: str | None = typer.Option(
        None, "--rotate", help="Also rotate every query by these degrees: 0,60,120,180,240,300."
    ),
    weather: list[str] = typer.Option(
        [], "--weather", help="Weather on the queries, NAME:key=value,... (repeatable)."
    ),
    compare_precision: bool = typer.Option(
        False, "--compare-precision", help="Also run the other precision (fp32/bf16)."
    ),
    precision: str | None = typer.Option(
        None, "--precision", help="fp32 | bf16 | auto (default: the recipe's precision)."
    ),
    device: str | None = typer.Option(None, "--device", help="auto | cpu | cuda[:N]."),
    run: str | None = typer.Option(
        None, "--run", help="Log to this MLflow run (e.g. the training run) instead of a new one."
    ),
    no_track: bool = typer.Option(False, "--no-track", help="Do not log to MLflow."),
    no_log_checkpoint: bool = typer.Option(
        False, "--no-log-checkpoint", help="Do not copy the checkpoint into a new eval run."
    ),
    tracking_uri: str | None = typer.Option(None, "--tracking-uri", help="MLflow tracking URI."),
    output: Path | None = typer.Option(None, "--output", "-o", help="Folder for CSVs and plots."),
    as_json: bool = typer.Option(False, "--json", help="Print every metric as JSON."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
) -> None:
    """Evaluate a checkpoint on every test split of the recipe (AR@N, max F1, PR-AUC)."""
    from ..evaluation import evaluate
    from ..evaluation.report import results_table
    from ..plugins import get_registries
    from ..validate import load_spec

    spec = load_spec(recipe, overrides, get_registries())
    from .. import distributed

    if distributed.env_world_size() > 1:  # under torchrun: descriptors sharded and gathered
        _evaluate_distributed(spec, evaluate, checkpoint, split, rotate, weather,
                              compare_precision, precision, device)
        if not distributed.is_main():
            distributed.teardown()
            return
    with progress_bars(quiet or as_json) as bars:
        report = evaluate(
            spec,
            checkpoint=checkpoint,
            splits=split or None,
            rotate=parse_angles(rotate),
            weather=weather or None,
            compare_precision=compare_precision,
            precision=precision,
            device=device,
            output_dir=output,
            track=not no_track,
            run_id=run,
            tracking_uri=tracking_uri,
            log_checkpoint=not no_log_checkpoint,
            progress=bars,  # type: ignore[arg-type]
        )
    if as_json:
        write_json(report.to_dict())
        return
    console.print(results_table(report))
    console.print(report.precision_line(), highlight=False)
    for note in report.notes:
        err_console.print(f"[yellow]note:[/] {note}", highlight=False)
    for split_name in report.splits:
        delta = report.metrics().get(f"eval.{split_name}.bf16_delta_ar1")
        if delta is not None:
            console.print(f"{split_name}: AR@1 bf16 - fp32 = {delta:+.2f} points", highlight=False)
    console.print(f"per-query results and plots: {report.output_dir}", highlight=False)
    if report.run_id:
        console.print(f"MLflow run: {report.run_id}", highlight=False)
