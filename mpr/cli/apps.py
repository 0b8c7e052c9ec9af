"""The Typer applications every command module attaches its commands to."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="mpr",
    help="Multimodal place recognition: plugins, recipes, data, training and evaluation.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
recipe_app = typer.Typer(help="Show and check recipes.", no_args_is_help=True)
data_app = typer.Typer(help="Inspect, prepare and synthesize datasets.", no_args_is_help=True)
model_app = typer.Typer(help="Inspect models built from recipes.", no_args_is_help=True)

app.add_typer(recipe_app, name="recipe")
app.add_typer(data_app, name="data")
app.add_typer(model_app, name="model")
