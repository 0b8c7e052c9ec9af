"""``mpr recipe show|check``."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.syntax import Syntax
from rich.table import Table

from ..recipe import load_recipe
from ..validate import check_recipe
from .apps import recipe_app
from .common import RECIPE_ARG, SET_OPT, console, err_console, reports_errors


@recipe_app.command("show")
@reports_errors
def show(
    recipe: Path = RECIPE_ARG,
    overrides: list[str] = SET_OPT,
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of YAML."),
) -> None:
    """Print the resolved recipe (extends chain merged, overrides applied)."""
    resolved = load_recipe(recipe, overrides)
    if as_json:
        typer.echo(json.dumps(resolved.data, indent=2))
        return
    console.print(Syntax(resolved.to_yaml(), "yaml", theme="ansi_dark", background_color="default"))


@recipe_app.command("check")
@reports_errors
def check(
    recipe: Path = RECIPE_ARG,
    overrides: list[str] = SET_OPT,
    as_json: bool = typer.Option(False, "--json", help="Print the problems as JSON."),
) -> None:
    """Validate every component name, setting, type and reference; exit 1 on problems."""
    resolved = load_recipe(recipe, overrides)
    problems = check_recipe(resolved)
    if as_json:
        typer.echo(json.dumps({
            "recipe": str(recipe),
            "ok": not problems,
            "problems": [
                {"path": p.path, "message": p.message, "origin": p.origin,
                 "suggestion": p.suggestion}
                for p in problems
            ],
        }, indent=2))
        if problems:
            raise typer.Exit(1)
        return
    if not problems:
        data = resolved.data
        console.print(
            f"[green]ok[/] {recipe}: {len(data.get('sensors') or {})} sensors, "
            f"{len(data.get('branches') or {})} branches, "
            f"{len(data.get('losses') or [])} losses"
        )
        return
    table = Table(title=f"{len(problems)} problem(s) in {recipe}", show_lines=False)
    table.add_column("key", style="bold")
    table.add_column("problem")
    table.add_column("suggestion", style="green")
    table.add_column("from", style="dim")
    for p in problems:
        table.add_row(p.path, p.message, f"did you mean {p.suggestion}?" if p.suggestion else "",
                      p.origin)
    err_console.print(table)
    raise typer.Exit(1)
