"""How far a fused row of a study is above its best single-modality row, per condition.

Usage::

    python scripts/fusion_margin.py RESULTS_CSV \
        [--pair lrfusionpr=lidar_only,radar_only ...] [--metric ar1] [--split town] \
        [--output fusion_margin.md]

For every condition of ``results.csv`` (written by ``mpr study``) and every ``--pair
FUSED=SINGLE,...`` (recipe labels of the suite) it gives, as a Markdown table, the fused row's
mean over the seeds minus the best single row's mean (the single row with the higher mean in
that condition), and the same difference seed by seed (each seed's fused value minus the best
single value of that seed). Fusion is within 1 point of its best single modality or above it
in a condition when the difference is at least -1. ``make results`` writes
``docs/results/study/fusion_margin.md`` with it.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path

Values = dict[str, dict[str, dict[int, float]]]  # recipe -> condition -> seed -> value


def read_values(path: Path, metric: str, split: str) -> tuple[Values, list[str]]:
    """The metric's values by recipe, condition and seed, and the conditions in file order."""
    values: Values = defaultdict(lambda: defaultdict(dict))
    conditions: list[str] = []
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            if row["metric"] != metric or row["split"] != split:
                continue
            values[row["recipe"]][row["condition"]][int(row["seed"])] = float(row["value"])
            if row["condition"] not in conditions:
                conditions.append(row["condition"])
    return values, conditions


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs)


def margins(values: Values, conditions: list[str], fused: str,
            singles: list[str]) -> list[tuple[str, str, float, dict[int, float]]]:
    """Per condition: the best single row (by mean), the mean margin and each seed's margin,
    over the seeds every row has in that condition (a condition without one is left out)."""
    out = []
    for condition in conditions:
        rows = {r: values[r].get(condition, {}) for r in [fused, *singles]}
        seeds = sorted(set.intersection(*(set(by_seed) for by_seed in rows.values())))
        if not seeds:
            continue
        best = max(singles, key=lambda r: _mean([rows[r][s] for s in seeds]))
        per_seed = {s: rows[fused][s] - max(rows[r][s] for r in singles) for s in seeds}
        mean = _mean([rows[fused][s] for s in seeds]) - _mean([rows[best][s] for s in seeds])
        out.append((condition, best, mean, per_seed))
    return out


DEFAULT_PAIRS = ("lrfusionpr=lidar_only,radar_only",)


def parse_pair(text: str) -> tuple[str, list[str]]:
    fused, _, singles = text.partition("=")
    names = [n.strip() for n in singles.split(",") if n.strip()]
    if not fused.strip() or not names:
        raise SystemExit(f"--pair {text!r}: write FUSED=SINGLE[,SINGLE...] with recipe labels")
    return fused.strip(), names


def table(values: Values, conditions: list[str], fused: str, singles: list[str],
          metric: str) -> str:
    rows = margins(values, conditions, fused, singles)
    seeds = sorted({s for *_, per in rows for s in per})
    lines = [
        f"### {fused} minus the best of {', '.join(singles)} ({metric}, points)",
        "",
        "| condition | best single | mean | " + " | ".join(f"seed {s}" for s in seeds) + " |",
        "| --- | --- | ---: | " + " | ".join("---:" for _ in seeds) + " |",
    ]
    for condition, best, mean, per_seed in rows:
        cells = " | ".join(f"{per_seed[s]:+.2f}" if s in per_seed else "" for s in seeds)
        lines.append(f"| {condition} | {best} | {mean:+.2f} | {cells} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path)
    parser.add_argument("--pair", action="append", default=None,
                        help="FUSED=SINGLE[,SINGLE...] (default: %(default)s)")
    parser.add_argument("--metric", default="ar1")
    parser.add_argument("--split", default="town")
    parser.add_argument("--output", type=Path, default=None,
                        help="write the tables to this file instead of standard output")
    args = parser.parse_args(argv)
    pairs = [parse_pair(p) for p in (args.pair or DEFAULT_PAIRS)]
    if not args.results.is_file():
        print(f"error: {args.results}: no such file", file=sys.stderr)
        return 2
    values, conditions = read_values(args.results, args.metric, args.split)
    missing = sorted({r for fused, singles in pairs for r in [fused, *singles]} - set(values))
    if missing:
        print(f"error: {args.results}: no {args.metric} rows for {', '.join(missing)} on split "
              f"'{args.split}'; recipes there: {', '.join(sorted(values))}", file=sys.stderr)
        return 2
    command = " ".join(["python scripts/fusion_margin.py", str(args.results),
                        *[f"--pair {fused}={','.join(singles)}" for fused, singles in pairs]])
    text = f"<!-- generated by `{command}`: do not edit by hand -->\n" + "\n".join(
        table(values, conditions, fused, singles, args.metric) for fused, singles in pairs)
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
