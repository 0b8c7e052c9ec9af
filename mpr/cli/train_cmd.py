"""``mpr train RECIPE [--set ...] [--resume RUN_OR_CHECKPOINT] [--quiet]``."""

from __future__ import annotations

from pathlib import Path

import typer

from ..errors import RecipeError
from .apps import app
from .common import SET_HELP, console, err_console, reports_errors


@app.command("train")
@reports_errors
def train_command(
    recipe: Path | None = typer.Argument(
        None, help="Recipe YAML file (optional with --resume: the checkpoint's recipe is used)."
    ),
    overrides: list[str] = typer.Option([], "--set", help=SET_HELP),
    resume: str | None = typer.Option(
        None,
        "--resume",
        help="Go on with a run: its run id, run directory or a checkpoint file.",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Log lines only, no progress bars."),
) -> None:
    """Train the recipe's model; checkpoints go to <train.output>/<experiment>/<run id>/."""
    from ..recipe import load_recipe
    from ..training import TrainingInterrupted, train
    from ..validate import check_recipe

    data = None
    if recipe is not None:
        resolved = load_recipe(recipe, overrides)
        problems = check_recipe(resolved)
        if problems:
            listed = "\n  ".join(str(p) for p in problems)
            raise RecipeError(f"{recipe}: {len(problems)} problem(s):\n  {listed}")
        data = resolved.data
    elif overrides:
        raise RecipeError("--set needs a RECIPE; a resumed run keeps its checkpoint's recipe")
    elif resume is None:
        raise RecipeError("give a RECIPE to train, or --resume RUN_OR_CHECKPOINT")
    try:
        result = train(data, resume=resume, quiet=quiet)
    except TrainingInterrupted as exc:
        err_console.print(f"[bold red]{exc}[/]", highlight=False)
        raise typer.Exit(exc.exit_code) from None
    console.print(f"run {result.run_id} finished: {result.checkpoint}", highlight=False)
