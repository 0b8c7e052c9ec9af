"""scripts/embed_results.py: the README's study tables are the committed docs/results tables."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("embed_results", ROOT / "scripts" /
                                                  "embed_results.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["embed_results"] = module
    spec.loader.exec_module(module)
    return module


def test_the_readme_shows_the_committed_study_tables() -> None:
    embed = _script()
    text, count = embed.embed(ROOT / "README.md", ROOT)
    assert count >= 1
    assert text == (ROOT / "README.md").read_text(encoding="utf-8"), (
        "README.md's results tables differ from docs/results/: run `make results`")


def test_a_block_is_replaced_by_the_first_table_of_its_file(tmp_path: Path) -> None:
    embed = _script()
    (tmp_path / "t.md").write_text("# title\n\nintro\n\n| a | b |\n| - | - |\n| 1 | 2 |\n\n"
                                   "| other | table |\n", encoding="utf-8")
    doc = tmp_path / "doc.md"
    doc.write_text("before\n<!-- results t.md -->\n| stale |\n<!-- /results -->\nafter\n",
                   encoding="utf-8")
    assert embed.main([str(doc), "--check"]) == 1
    assert "| stale |" in doc.read_text()
    assert embed.main([str(doc)]) == 0
    assert doc.read_text() == ("before\n<!-- results t.md -->\n| a | b |\n| - | - |\n"
                               "| 1 | 2 |\n<!-- /results -->\nafter\n")
    assert embed.main([str(doc), "--check"]) == 0
    doc.write_text("<!-- results t.md#2 -->\n<!-- /results -->\n", encoding="utf-8")
    assert embed.main([str(doc)]) == 0
    assert doc.read_text() == "<!-- results t.md#2 -->\n| other | table |\n<!-- /results -->\n"
    doc.write_text("<!-- results t.md#3 -->\n<!-- /results -->\n", encoding="utf-8")
    with pytest.raises(SystemExit, match=r"no table #3 \(it has 2\)"):
        embed.main([str(doc)])
    (tmp_path / "t.md").write_text("no table here\n", encoding="utf-8")
    with pytest.raises(SystemExit, match="t.md: no Markdown table"):
        embed.main([str(doc)])
