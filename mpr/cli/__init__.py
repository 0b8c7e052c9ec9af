"""The ``mpr`` command line: a thin layer over the Python API."""

from __future__ import annotations

import os
from typing import Optional

import typer

from ..plugins import DISABLE_ENV
from .apps import app

# Command modules attach their commands to the apps on import.
from . import plugins_cmd, recipe_cmd  # noqa: E402,F401,I001


@app.callback()
def _root(
    disable_plugins: Optional[str] = typer.Option(  # noqa: UP007 (typer needs Optional)
        None,
        "--disable-plugins",
        help=f"Comma-separated plugin names to disable (also ${DISABLE_ENV}).",
    ),
) -> None:
    if disable_plugins:
        existing = os.environ.get(DISABLE_ENV, "")
        os.environ[DISABLE_ENV] = ",".join(p for p in (existing, disable_plugins) if p)


def main() -> None:
    """Console-script entry point."""
    app()
