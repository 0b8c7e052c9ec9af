"""What ``mpr eval`` produces: one :class:`VariantResult` per split and query variant, gathered
in an :class:`EvalReport` (metric names, the paper-layout table rows, the ``--json``
document)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .metrics import Metrics
from .retrieval import Neighbours
from .variants import QueryVariant


@dataclass
class VariantResult:
    """One row of one split: metrics and the per-query retrieval results."""

    split: str
    variant: QueryVariant
    precision: str
    primary_precision: bool
    metrics: Metrics
    query_ids: list[str]
    query_xy: np.ndarray
    neighbours: Neighbours
    correct: np.ndarray
    has_positive: np.ndarray
    csv_path: Path | None = None

    @property
    def key(self) -> str:
        """The metric-name part of this row ("" for the clear row at the recipe precision)."""
        parts = [self.variant.key] if self.variant.key else []
        if not self.primary_precision:
            parts.append(self.precision)
        return ".".join(parts)

    @property
    def label(self) -> str:
        label = self.variant.label
        return label if self.primary_precision else f"{label} ({self.precision})"

    def metric_dict(self) -> dict[str, float]:
        return self.metrics.as_dict()


@dataclass
class EvalReport:
    """Everything ``mpr eval`` prints, logs and saves."""

    name: str
    precision: str
    results: list[VariantResult]
    splits: list[str]
    output_dir: Path
    checkpoint: str | None = None
    run_id: str | None = None
    notes: list[str] = field(default_factory=list)
    artifacts: list[Path] = field(default_factory=list)
    database_xy: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    precision_requested: str = ""  # fp32 | bf16 | auto ("" where unknown)
    precision_reason: str = ""  # why ``precision`` ran
    retriever: dict[str, Any] = field(default_factory=dict)  # the search that ran (its config)

    def precision_line(self) -> str:
        """``precision: bf16 (auto: <reason>)``: which precision ran and why."""
        why = self.precision_reason or "as asked"
        prefix = "auto: " if self.precision_requested == "auto" else ""
        line = f"precision: {self.precision} ({prefix}{why})"
        if self.retriever:
            settings = ", ".join(f"{k} {v}" for k, v in self.retriever.items() if k != "name")
            line += f"; retriever: {self.retriever['name']}"
            line += f" ({settings})" if settings else ""
        return line

    def result(self, split: str, key: str = "") -> VariantResult:
        for r in self.results:
            if r.split == split and r.key == key:
                return r
        raise KeyError(f"no result for split '{split}' row '{key or 'clear'}'")

    def metrics(self) -> dict[str, float]:
        """Flat metric names: ``eval.<split>[.<row>].<metric>``, ``eval.<metric>`` for the
        first split's clear row, and ``eval.<split>.bf16_delta_ar1`` when both precisions ran."""
        out: dict[str, float] = {}
        for r in self.results:
            prefix = ".".join(p for p in ("eval", r.split, r.key) if p)
            for k, v in r.metric_dict().items():
                out[f"{prefix}.{k}"] = v
        if self.splits:
            first = self.result(self.splits[0])
            out.update({f"eval.{k}": v for k, v in first.metric_dict().items()})
        for split in self.splits:
            rows = {r.precision: r for r in self.results if r.split == split and r.variant.clear}
            if {"fp32", "bf16"} <= set(rows):
                delta = rows["bf16"].metrics.recall[1] - rows["fp32"].metrics.recall[1]
                out[f"eval.{split}.bf16_delta_ar1"] = delta
        return out

    def rows(self) -> list[tuple[str, dict[str, dict[str, float]]]]:
        """Table rows in the paper's layout: (row label, {split: {metric: value}})."""
        labels: dict[str, str] = {}
        for r in self.results:
            labels.setdefault(r.key, self.name if not r.key else f"  {r.label}")
        table: list[tuple[str, dict[str, dict[str, float]]]] = []
        for key, label in labels.items():
            cells = {r.split: r.metric_dict() for r in self.results if r.key == key}
            table.append((label, cells))
        return table

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document."""
        return {
            "name": self.name,
            "precision": self.precision,
            "precision_requested": self.precision_requested,
            "precision_reason": self.precision_reason,
            "retriever": dict(self.retriever),
            "checkpoint": self.checkpoint,
            "run_id": self.run_id,
            "output_dir": str(self.output_dir),
            "notes": list(self.notes),
            "metrics": self.metrics(),
            "results": [
                {
                    "split": r.split,
                    "row": r.key or "clear",
                    "label": r.label,
                    "precision": r.precision,
                    "angle_deg": math.degrees(r.variant.angle),
                    "augmentations": r.variant.augmentations,
                    "metrics": r.metric_dict(),
                    "recall_percent_n": r.metrics.percent_n,
                    "queries_csv": str(r.csv_path) if r.csv_path else None,
                }
                for r in self.results
            ],
            "artifacts": [str(p) for p in self.artifacts],
        }
