"""``mpr convert NAME SRC OUT``: import a foreign checkpoint through a registered converter."""

from __future__ import annotations

from pathlib import Path

import typer

from ..plugins import get_registries
from ..recipe import load_recipe
from .apps import app
from .common import SET_HELP, console, reports_errors


@app.command("convert")
@reports_errors
def convert(
    converter: str = typer.Argument(..., help="Registered converter name (e.g. lrfusionpr)."),
    src: Path = typer.Argument(..., help="The foreign checkpoint to read."),
    out: Path = typer.Argument(..., help="Where to write the mpr checkpoint."),
    recipe: Path | None = typer.Option(
        None,
        "--recipe",
        help="Convert into this recipe's architecture (default: the converter's own).",
    ),
    overrides: list[str] = typer.Option([], "--set", help=SET_HELP + " Needs --recipe."),
) -> None:
    """Write an mpr checkpoint (loadable with torch.load(weights_only=True)) from SRC."""
    if overrides and recipe is None:
        raise typer.BadParameter("--set needs --recipe", param_hint="--set")
    registry = get_registries().converters
    target = load_recipe(recipe, overrides).data if recipe is not None else None
    written = registry.build({"name": converter}).convert(src, out, target)
    console.print(f"wrote {written}")
