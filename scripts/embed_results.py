"""Copy the study tables under docs/results/ into the Markdown files that show them.

A document marks each embedded table with two comments::

    <!-- results docs/results/quickstart/modality.md -->
    | ... the table, replaced on every run ... |
    <!-- /results -->

and this script replaces what lies between them with the first Markdown table of the named
file, or its N-th with ``file.md#N`` (``mpr study SUITE --render-only --into
docs/results/SUITE`` writes those files).
``--check`` changes nothing and exits 1 when a document is out of date. ``make results`` runs
it on README.md after rendering every committed study.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

BLOCK = re.compile(r"(<!-- results (?P<source>\S+) -->\n)(?P<body>.*?)(<!-- /results -->)",
                   re.DOTALL)


def nth_table(path: Path, n: int = 1) -> str:
    """The ``n``-th run (from 1) of lines starting with ``|`` in ``path``."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise SystemExit(f"{path}: cannot read the results table ({exc.strerror or exc})") from None
    tables: list[list[str]] = []
    previous = False
    for line in lines:
        table_line = line.startswith("|")
        if table_line and not previous:
            tables.append([])
        if table_line:
            tables[-1].append(line)
        previous = table_line
    if not tables:
        raise SystemExit(f"{path}: no Markdown table in it")
    if not 1 <= n <= len(tables):
        raise SystemExit(f"{path}: no table #{n} (it has {len(tables)})")
    return "\n".join(tables[n - 1]) + "\n"


def table_of(root: Path, source: str) -> str:
    """The table a block names: ``file.md`` (its first) or ``file.md#N``."""
    name, _, number = source.partition("#")
    if number and not number.isdigit():
        raise SystemExit(f"results block '{source}': write file.md#N with N a number")
    return nth_table(root / name, int(number) if number else 1)


def embed(document: Path, root: Path) -> tuple[str, int]:
    """The document with every results block refreshed, and how many blocks it has."""
    text = document.read_text(encoding="utf-8")
    count = 0

    def refresh(match: re.Match[str]) -> str:
        nonlocal count
        count += 1
        return match.group(1) + table_of(root, match.group("source")) + match.group(4)

    return BLOCK.sub(refresh, text), count


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("documents", nargs="+", type=Path)
    parser.add_argument("--check", action="store_true",
                        help="change nothing; exit 1 if a document is out of date")
    args = parser.parse_args(argv)
    stale = []
    for document in args.documents:
        new, count = embed(document, document.resolve().parent)
        if new != document.read_text(encoding="utf-8"):
            stale.append(document)
            if not args.check:
                document.write_text(new, encoding="utf-8")
        print(f"{document}: {count} results table(s)"
              + (" out of date" if args.check and document in stale else ""))
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
