"""``mpr index build`` and ``query`` share the model options: each one reaches ``mpr.load``,
and a query applies the database's own ``--set`` overrides before its own."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest
from typer.testing import CliRunner

import mpr.api
import mpr.placedb
from mpr.cli import app
from mpr.errors import MprError

OPTIONS = ["--set", "b=2", "--device", "cpu", "--precision", "fp32", "--tracking-uri", "file:x"]


@pytest.fixture
def loads(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, dict[str, Any]]]:
    calls: list[tuple[str, dict[str, Any]]] = []

    def load(source: str, **kwargs: Any) -> None:
        calls.append((source, kwargs))
        raise MprError("stopped after load")

    monkeypatch.setattr(mpr.api, "load", load)
    return calls


def expected(overrides: list[str]) -> dict[str, Any]:
    return {"overrides": overrides, "device": "cpu", "precision": "fp32", "tracking_uri": "file:x"}


def test_build_passes_the_model_options(loads: list[tuple[str, dict[str, Any]]]) -> None:
    done = CliRunner().invoke(app, ["index", "build", "model.pt", *OPTIONS, "--batch-size", "3"])
    assert done.exit_code == 1 and "stopped after load" in done.output, done.output
    assert loads == [("model.pt", expected(["b=2"]))]


def test_query_puts_the_database_overrides_first(
    loads: list[tuple[str, dict[str, Any]]], monkeypatch: pytest.MonkeyPatch
) -> None:
    stored = SimpleNamespace(session={"overrides": ["a=1"]}, model_source="built.pt")
    monkeypatch.setattr(mpr.placedb.PlaceDatabase, "load", staticmethod(lambda path: stored))
    done = CliRunner().invoke(app, ["index", "query", "map.mprdb", *OPTIONS, "--chunk", "7"])
    assert done.exit_code == 1 and "stopped after load" in done.output, done.output
    assert loads == [("built.pt", expected(["a=1", "b=2"]))]
