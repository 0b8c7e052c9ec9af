"""Helpers shared by the command modules: output, error handling, the common recipe argument
and ``--set`` option, checked recipe loading and progress-bar columns.

Output rule: machine-readable text (YAML, JSON, CSV) goes through :func:`write_raw` /
:func:`write_json`, never through a console; tables and messages go through ``console`` /
``err_console``, which fit a terminal but never wrap, fold or cut text off one (a pipe, a log).
"""

from __future__ import annotations

import errno
import functools
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import typer
from rich.markup import escape

from ..console import OutputConsole
from ..errors import MprError, RecipeError
from ..signals import INTERRUPTED

if TYPE_CHECKING:  # pragma: no cover
    from rich.progress import ProgressColumn

    from ..recipe import Recipe

console = OutputConsole()
err_console = OutputConsole(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])

SET_HELP = "Override a recipe key: --set a.b.c=value (value parsed as YAML). Repeatable."

RECIPE_ARG = typer.Argument(
    ...,
    metavar="RECIPE",
    help="A recipe YAML file, or the name of a bundled or plugin recipe such as "
    "lrfusionpr/base (`mpr recipe list` shows them).",
)
SET_OPT = typer.Option([], "--set", help=SET_HELP)


def load_checked_recipe(recipe: Path, overrides: list[str]) -> Recipe:
    """The resolved recipe; a recipe with problems raises one ``RecipeError`` listing them."""
    from ..plugins import get_registries
    from ..recipe import load_recipe
    from ..validate import check_recipe

    resolved = load_recipe(recipe, overrides)
    problems = check_recipe(resolved, get_registries())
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


def write_raw(text: str) -> None:
    """Machine-readable text (YAML, CSV, JSON) to stdout exactly as given, newline-terminated:
    no width limit, markup, highlighting or colour, whatever stdout is."""
    try:
        sys.stdout.write(text if text.endswith("\n") else text + "\n")
        sys.stdout.flush()
    except OSError as exc:
        if exc.filename is None and not isinstance(exc, BrokenPipeError):
            exc.filename = "standard output"
        raise


def write_json(document: Any) -> None:
    """``document`` as indented JSON on stdout (values JSON cannot hold written as strings)."""
    write_raw(json.dumps(document, indent=2, default=str))


def describe_os_error(exc: OSError) -> str:
    """One line for an ``OSError``: the path(s), the reason in words and any notes added to the
    exception (e.g. how much space a write needed), such as
    ``/data/cache/images.npy: no space left on device (needs 1.2 GB)``."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.errno == errno.ENOSPC:
        reason = "no space left on device"
    elif reason[:1].isupper() and not reason[1:2].isupper():
        reason = reason[0].lower() + reason[1:]
    paths = [os.fsdecode(p) for p in (exc.filename, exc.filename2) if p is not None]
    text = f"{' -> '.join(paths)}: {reason}" if paths else reason
    notes = [str(n) for n in getattr(exc, "__notes__", ())]
    return f"{text} ({'; '.join(notes)})" if notes else text


def _command_path() -> str:
    """``mpr data prepare`` for the command running now (``mpr`` outside one)."""
    try:  # Typer >= 0.26 runs on its own copy of click
        from typer._click.globals import get_current_context
    except ImportError:  # pragma: no cover
        from click import get_current_context
    ctx = get_current_context(silent=True)
    return ctx.command_path if ctx is not None else "mpr"


def reports_errors(func: F) -> F:
    """Print an ``MprError`` or an ``OSError`` (disk full, permission denied, ...) as one clear
    line (no traceback) and exit 1; Ctrl-C exits 130; a closed pipe (``| head``) is left to
    click, which exits 1 silently."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except MprError as exc:
            err_console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            err_console.print(f"[bold red]{INTERRUPTED}[/]")
            sys.exit(130)
        except BrokenPipeError:
            raise  # click exits 1 quietly (``mpr ... | head``)
        except OSError as exc:
            err_console.print(
                f"[bold red]error:[/] {escape(_command_path())} failed: "
                f"{escape(describe_os_error(exc))}",
                highlight=False,
            )
            raise typer.Exit(1) from None

    return wrapper  # type: ignore[return-value]
