"""The tables and figures of ``mpr study``, rendered from ``results.csv`` alone.

Each cell is the mean over seeds, ``± `` the sample standard deviation when there are two
or more seeds. AR@N is in percent, max F1 in [0, 1] (as in ``mpr eval``). Tables are Markdown
in the paper's layouts; figures are PNG (matplotlib, Agg backend), error bars one standard
deviation over seeds.
"""

from __future__ import annotations

import csv
import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from .errors import MprError

COLUMNS = ("suite", "recipe", "row", "modality", "seed", "condition", "kind", "level", "split",
           "metric", "value", "run_id")
METRICS = (("ar1", "AR@1"), ("ar5", "AR@5"), ("ar10", "AR@10"), ("max_f1", "max F1"))
WEATHER_KINDS = ("clear", "fog", "rain", "snow")


def write_csv(path: Path, rows: Iterable[Mapping[str, Any]]) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(path)
    return path


def read_csv(path: Path) -> list[dict[str, Any]]:
    """The rows of a study's results.csv (seed as int, value and level as float)."""
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
    except OSError as exc:
        raise MprError(f"{path}: cannot read the study results ({exc.strerror or exc}); run "
                       "the study first (without --render-only)") from exc
    missing = [c for c in COLUMNS if rows and c not in rows[0]]
    if missing:
        raise MprError(f"{path}: not a study results file (no column '{missing[0]}'; "
                       f"expected {', '.join(COLUMNS)})")
    for row in rows:
        row["seed"] = int(row["seed"])
        row["value"] = float(row["value"])
        row["level"] = float(row["level"]) if row["level"] not in ("", None) else None
    return rows


class Results:
    """results.csv rows indexed by (recipe, condition, split, metric) -> values over seeds."""

    def __init__(self, rows: Sequence[Mapping[str, Any]]) -> None:
        self.cells: dict[tuple[str, str, str, str], list[float]] = {}
        self.recipes: dict[str, tuple[str, str]] = {}  # label -> (row name, modality)
        self.conditions: dict[str, tuple[str, float | None]] = {}  # key -> (kind, level)
        self.splits: list[str] = []
        self.seeds: set[int] = set()
        for r in rows:
            level = r["level"] if r["level"] not in ("", None) else None
            self.recipes.setdefault(r["recipe"], (r["row"], r["modality"]))
            self.conditions.setdefault(r["condition"], (r["kind"], level))
            if r["split"] not in self.splits:
                self.splits.append(r["split"])
            self.seeds.add(int(r["seed"]))
            key = (r["recipe"], r["condition"], r["split"], r["metric"])
            self.cells.setdefault(key, []).append(float(r["value"]))

    def values(self, recipe: str, condition: str, split: str, metric: str) -> list[float]:
        return self.cells.get((recipe, condition, split, metric), [])

    def of_kind(self, *kinds: str) -> list[str]:
        return [k for k, (kind, _) in self.conditions.items() if kind in kinds]

    def cell(self, recipe: str, condition: str, split: str, metric: str) -> str:
        return format_cell(self.values(recipe, condition, split, metric), metric)


def mean_std(values: Sequence[float]) -> tuple[float, float | None]:
    """The mean and the sample standard deviation (None for a single value)."""
    mean = statistics.fmean(values)
    return mean, statistics.stdev(values) if len(values) > 1 else None


def format_cell(values: Sequence[float], metric: str) -> str:
    finite = [v for v in values if not math.isnan(v)]
    if not finite:
        return "-"
    digits = 4 if metric in ("max_f1", "pr_auc") else 2
    mean, std = mean_std(finite)
    return f"{mean:.{digits}f}" if std is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


def condition_label(key: str, kind: str, level: float | None) -> str:
    if kind == "fog" and level is not None and key == f"fog{level:g}":
        return f"fog {level:g} m"
    if kind == "rotate" and level is not None:
        return f"{level:g}°"
    return key


def _table(header: Sequence[str], rows: Iterable[Sequence[str]],
           right_from: int = 1) -> list[str]:
    align = ["---" if i < right_from else "---:" for i in range(len(header))]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(align) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def _label(res: Results, key: str) -> str:
    kind, level = res.conditions[key]
    return condition_label(key, kind, level)


def _seeds_line(res: Results) -> str:
    seeds = ", ".join(map(str, sorted(res.seeds)))
    if len(res.seeds) == 1:
        return f"one seed ({seeds})"
    return f"mean ± sample standard deviation over {len(res.seeds)} seeds ({seeds})"


def ablation_table(res: Results, split: str) -> list[str]:
    """Architecture ablation: one row per recipe; clear AR@N / max F1 and AR@1 averaged over
    every weather condition of the suite."""
    weather = res.of_kind("clear", "fog", "rain", "snow")
    header = ["Model", *(t for _, t in METRICS), "AR@1 mean over clear + weather"]
    rows = []
    for recipe, (row, _) in res.recipes.items():
        cells = [res.cell(recipe, "clear", split, m) for m, _ in METRICS]
        per_seed = _mean_over(res, recipe, weather, split)
        rows.append([row, *cells, format_cell(per_seed, "ar1")])
    return _table(header, rows)


def _mean_over(res: Results, recipe: str, conditions: Sequence[str], split: str) -> list[float]:
    """Per seed, AR@1 averaged over ``conditions`` (only where every condition has a value)."""
    columns = [res.values(recipe, c, split, "ar1") for c in conditions]
    if not columns or any(len(c) != len(columns[0]) for c in columns):
        return []
    return [statistics.fmean(vals) for vals in zip(*columns, strict=True)]


def _by_modality(res: Results) -> list[tuple[str, tuple[str, str]]]:
    """The recipes grouped L, R, LR, as the paper's tables (stable within a group)."""
    order = {"L": 0, "R": 1, "LR": 2}
    return sorted(res.recipes.items(), key=lambda kv: order.get(kv[1][1], 3))


def modality_table(res: Results, split: str) -> list[str]:
    """Input modality: AR@1 per weather condition, rows ordered L, R, LR."""
    conditions = res.of_kind(*WEATHER_KINDS)
    header = ["Modality", "Model", *(_label(res, c) for c in conditions)]
    rows = [[mod, row, *(res.cell(recipe, c, split, "ar1") for c in conditions)]
            for recipe, (row, mod) in _by_modality(res)]
    return _table(header, rows, right_from=2)


def _fog_columns(res: Results) -> list[str]:
    fog = [k for k in res.of_kind("fog") if res.conditions[k][1] is not None]
    fog.sort(key=lambda k: -(res.conditions[k][1] or 0.0))
    return ([c for c in res.of_kind("clear")] + fog) if fog else []


def fog_table(res: Results, split: str) -> list[str]:
    """AR@1 versus fog visibility (clear first, then decreasing visibility)."""
    columns = _fog_columns(res)
    header = ["Model", *(_label(res, c) for c in columns)]
    rows = [[row, *(res.cell(recipe, c, split, "ar1") for c in columns)]
            for recipe, (row, _) in res.recipes.items()]
    return _table(header, rows) if columns else []


def _rotation_columns(res: Results) -> list[str]:
    return sorted(res.of_kind("rotate"), key=lambda k: res.conditions[k][1] or 0.0)


def rotation_table(res: Results, split: str) -> list[str]:
    """AR@1 versus query rotation angle."""
    columns = _rotation_columns(res)
    header = ["Model", *(_label(res, c) for c in columns)]
    rows = [[row, *(res.cell(recipe, c, split, "ar1") for c in columns)]
            for recipe, (row, _) in res.recipes.items()]
    return _table(header, rows) if columns else []


def methods_table(res: Results, condition: str) -> list[str]:
    """The methods comparison: AR@1, AR@5, AR@10, max F1 per split, with a modality column."""
    header = ["Method", "Modality"]
    header += [f"{s} {t}" if i == 0 else t for s in res.splits for i, (_, t) in
               enumerate(METRICS)]
    rows = []
    for recipe, (row, mod) in _by_modality(res):
        cells = [res.cell(recipe, condition, s, m) for s in res.splits for m, _ in METRICS]
        rows.append([row, mod, *cells])
    return _table(header, rows, right_from=2)


def _per_split(title: str, res: Results, make: Any) -> list[str]:
    lines: list[str] = []
    for split in res.splits:
        table = make(res, split)
        if table:
            heading = f"{title}, split {split}" if len(res.splits) > 1 else title
            lines += [f"### {heading}", "", *table, ""]
    return lines


def markdown(table: str, res: Results, suite: str, source: str | None = None) -> list[str]:
    """The lines of one table's Markdown file ([] when the suite has no data for it);
    ``source`` is the SUITE argument that renders it again (default: the suite's name)."""
    if table == "methods":
        body: list[str] = []
        for condition in res.of_kind("clear") + [c for c in res.conditions if c != "clear"]:
            kind, level = res.conditions[condition]
            if kind == "rotate" and (level or 0.0) % 360.0 == 0.0:
                continue  # the clear table again
            title = f"queries rotated by {level:g}°" if kind == "rotate" else _label(res, condition)
            body += [f"### {title}", "", *methods_table(res, condition), ""]
    else:
        makers = {"ablation": ("Architecture ablation (clear queries)", ablation_table),
                  "modality": ("Input modality (AR@1)", modality_table),
                  "fog": ("AR@1 versus fog visibility", fog_table),
                  "rotation": ("AR@1 versus query rotation", rotation_table)}
        title, make = makers[table]
        body = _per_split(title, res, make)
    if not body:
        return []
    head = [f"<!-- generated by `mpr study {source or suite} --render-only`: do not edit by "
            "hand -->",
            f"## {suite}: {table}", "", f"{_seeds_line(res)}; AR@N in percent.", ""]
    return head + body


def figure(kind: str, res: Results, path: Path) -> Path | None:
    """AR@1 versus fog visibility (``fog``) or rotation angle (``rotation``), error bars over
    seeds, one line per recipe and split; None when the suite has no such conditions."""
    if kind == "fog":
        columns = [k for k in _fog_columns(res) if res.conditions[k][0] == "fog"]
        xlabel, title = "fog visibility (m)", "AR@1 versus fog visibility"
    else:
        columns = _rotation_columns(res)
        xlabel, title = "query rotation (degrees)", "AR@1 versus query rotation"
    if not columns:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = [res.conditions[c][1] or 0.0 for c in columns]
    lines = [(recipe, row, split) for recipe, (row, _) in res.recipes.items()
             for split in res.splits]  # fmt: skip
    # one colour and marker per line (tab10 repeats after ten), the legend beside the axes
    colours = plt.get_cmap("tab10" if len(lines) <= 10 else "tab20")
    markers = "os^Dv<>PXh"
    fig, ax = plt.subplots(figsize=(9.6 if len(lines) > 6 else 6.4, 4.0))
    try:
        for i, (recipe, row, split) in enumerate(lines):
            stats = [mean_std(v) if v else (math.nan, None)
                     for v in (res.values(recipe, c, split, "ar1") for c in columns)]
            means = [m for m, _ in stats]
            errs = [s or 0.0 for _, s in stats]
            name = row if len(res.splits) == 1 else f"{row} ({split})"
            line = ax.errorbar(xs, means, yerr=errs, marker=markers[i % len(markers)],
                               capsize=3, label=name, color=colours(i % colours.N))
            clear = res.values(recipe, "clear", split, "ar1")
            if kind == "fog" and clear:  # the clear queries' AR@1 as a dashed level
                ax.axhline(statistics.fmean(clear), linestyle="--", linewidth=1,
                           color=line.lines[0].get_color())
        if kind == "fog":
            ax.set_xscale("log")
            ax.invert_xaxis()
            xlabel += "; dashed: clear queries" if res.of_kind("clear") else ""
        ax.set_xticks(xs, [f"{x:g}" for x in xs])
        ax.minorticks_off()
        ax.set_xlabel(xlabel)
        ax.set_ylabel("AR@1 (%)")
        ax.set_title(f"{title} ({len(res.seeds)} seed{'s' if len(res.seeds) != 1 else ''})")
        ax.grid(True, alpha=0.3)
        if len(lines) > 6:
            ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
        else:
            ax.legend(fontsize="small")
        fig.tight_layout()
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)
    return path


def render(rows: Sequence[Mapping[str, Any]], folder: Path, tables: Sequence[str],
           suite: str, source: str | None = None) -> list[Path]:
    """Write ``<table>.md`` for every table with data, and ``fog.png`` / ``rotation.png``."""
    folder.mkdir(parents=True, exist_ok=True)
    res = Results(rows)
    written: list[Path] = []
    if not rows:
        return written
    for table in tables:
        lines = markdown(table, res, suite, source)
        if lines:
            path = folder / f"{table}.md"
            path.write_text("\n".join(lines), encoding="utf-8")
            written.append(path)
    for kind in ("fog", "rotation"):
        if kind in tables:
            made = figure(kind, res, folder / f"{kind}.png")
            if made is not None:
                written.append(made)
    return written
