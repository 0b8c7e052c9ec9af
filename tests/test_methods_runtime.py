"""benchmarks/methods_runtime.py on small recipes with tiny sizes."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path
from types import ModuleType

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "methods_runtime.py"
TINY = {"database": 40, "queries": 3, "iters": 2, "warmup": 1, "threads": 1}


@pytest.fixture(scope="module")
def runtime() -> ModuleType:
    spec = importlib.util.spec_from_file_location("methods_runtime", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["methods_runtime"] = module
    spec.loader.exec_module(module)
    return module


def test_the_table_of_a_method_without_parameters(runtime: ModuleType) -> None:
    (row,) = runtime.runtime_table(["methods/scan_context"], **TINY)
    assert row.recipe == "methods/scan_context" and row.retriever == "scan_context"
    assert row.descriptor_dim == 20 * 60 and row.parameters == 0 and row.gflops is None
    assert row.sensors == "lidar: PointCloud 65536"
    for ms in (row.render_ms, row.network_ms, row.extract_ms, row.query_ms, row.batch_query_ms):
        assert 0 < ms < 10_000 and math.isfinite(ms)
    assert row.k == 20 and row.database == 40 and row.threads == 1
    text = runtime.markdown([row])
    head, rule, line = text.strip().splitlines()
    assert head.count("|") == rule.count("|") == line.count("|") == len(runtime.COLUMNS) + 1
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[:6] == [
        "methods/scan_context",
        "lidar: PointCloud 65536",
        "1200",
        "scan_context",
        "0",
        "n/a",
    ]


def test_a_learned_recipe_has_parameters_and_flops(runtime: ModuleType) -> None:
    from mpr.plugins import get_registries
    from mpr.summary import summarize
    from mpr.validate import load_spec

    (row,) = runtime.runtime_table(["quickstart/radar_only"], **TINY)
    summary = summarize(load_spec("quickstart/radar_only", [], get_registries()))
    assert row.parameters == summary.parameters > 0
    assert row.gflops == pytest.approx(2 * summary.macs / 1e9) and row.gflops > 0
    assert row.retriever == "faiss_flat" and row.sensors == "radar: PolarScan 400"


def test_the_command_writes_markdown_and_json(
    runtime: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "runtime.md"
    args = [
        "methods/raplace",
        "--database",
        "5",
        "--queries",
        "2",
        "--iters",
        "1",
        "--warmup",
        "0",
        "--json",
        "--out",
        str(out),
    ]
    assert runtime.main(args) == 0
    (doc,) = json.loads(capsys.readouterr().out)
    assert doc["retriever"] == "shift_correlation" and doc["k"] == 5
    text = out.read_text()
    assert "load average before the run" in text and "benchmarks/methods_runtime.py" in text
    assert "| methods/raplace |" in text
    assert runtime.main(["methods/raplace", "--iters", "0"]) == 2
    assert "--iters must be at least 1" in capsys.readouterr().err
