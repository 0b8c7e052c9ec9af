"""Helpers shared by the command modules: console, error handling, the common recipe argument
and ``--set`` option, checked recipe loading and progress-bar columns."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import typer
from rich.console import Console

from ..errors import MprError, RecipeError

if TYPE_CHECKING:  # pragma: no cover
    from rich.progress import ProgressColumn

    from ..recipe import Recipe

console = Console()
err_console = Console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])

SET_HELP = "Override a recipe key: --set a.b.c=value (value parsed as YAML). Repeatable."

RECIPE_ARG = typer.Argument(..., help="Path of a recipe YAML file.")
SET_OPT = typer.Option([], "--set", help=SET_HELP)


def load_checked_recipe(recipe: Path, overrides: list[str]) -> Recipe:
    """The resolved recipe; a recipe with problems raises one ``RecipeError`` listing them."""
    from ..recipe import load_recipe
    from ..validate import check_recipe

    resolved = load_recipe(recipe, overrides)
    problems = check_recipe(resolved)
    if problems:
        listed = "\n  ".join(str(p) for p in problems)
        raise RecipeError(f"{recipe}: {len(problems)} problem(s):\n  {listed}")
    return resolved


def count_columns(unit: str) -> tuple[ProgressColumn, ...]:
    """Progress columns: description, bar, done/total ``unit``, elapsed and remaining time."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return (
        TextColumn("[bold cyan]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(unit),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )


def reports_errors(func: F) -> F:
    """Print an ``MprError`` as one clear message (no traceback) and exit 1."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except MprError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, markup=True)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            err_console.print("[bold red]interrupted[/]")
            sys.exit(130)

    return wrapper  # type: ignore[return-value]
