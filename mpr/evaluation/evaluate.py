"""``mpr eval`` as a Python API: descriptors, retrieval, metrics, plots, CSVs and MLflow.

``evaluate(recipe_data, checkpoint=...)`` evaluates every test split of ``data.test`` (or the
ones asked for): database and test-query descriptors are computed batch by batch
(``mpr.inference.compute_descriptors``), the queries are retrieved in the database with FAISS,
and AR@N / max F1 / PR-AUC are computed against positions (``data.test_radius``). Extra rows
come from query rotations, weather models on the queries and, with ``compare_precision``, the
other numeric precision. See ``docs/evaluation.md`` for the protocol and the metric names.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..components import ProgressCallback
from ..errors import MprError, RecipeError
from ..registry import Registries
from ..settings import EvalSettings, from_mapping
from .metrics import Metrics, evaluate_matches, percent_n
from .retrieval import Neighbours, search
from .variants import QueryVariant, VariantImages, parse_weather, rotation_variant, weather_variant

ProgressFactory = Callable[[str], ProgressCallback]
"""Given a description ("BS database"), returns the (done, total) callback of a new bar."""

TABLE_METRICS: tuple[str, ...] = ("ar1", "ar5", "ar10", "max_f1")
LOGGED: tuple[str, ...] = ("max_f1", "pr_auc", "queries", "queries_without_positive")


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


def eval_settings(recipe_data: Mapping[str, Any]) -> EvalSettings:
    return from_mapping(EvalSettings, dict(recipe_data.get("eval") or {}))


def test_splits(recipe_data: Mapping[str, Any], wanted: Sequence[str] | None = None) -> dict:
    """{label: dataset config} of ``data.test`` (only ``wanted`` ones when given)."""
    tests = (recipe_data.get("data") or {}).get("test") or {}
    if not isinstance(tests, Mapping) or not tests:
        raise RecipeError(
            "data.test lists no test split; add one, e.g. data.test.BS: {name: nuscenes, "
            "root: data/nuscenes, split: boston-seaport}"
        )
    if not wanted:
        return dict(tests)
    unknown = [w for w in wanted if w not in tests]
    if unknown:
        raise RecipeError(
            f"test split '{unknown[0]}' is not in data.test; valid: {', '.join(map(str, tests))}"
        )
    return {w: tests[w] for w in wanted}


def load_model(
    recipe_data: Mapping[str, Any] | None,
    checkpoint: str | Path,
    registries: Registries | None = None,
) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """(model with the checkpoint's weights, recipe used, checkpoint document).

    The model is built from ``recipe_data`` when given, else from the checkpoint's recipe;
    weights that do not fit the model are an error naming the first mismatched keys.
    """
    from ..checkpoint import load_checkpoint
    from ..model import build_model

    doc = load_checkpoint(checkpoint)
    recipe = dict(recipe_data) if recipe_data is not None else dict(doc["recipe"])
    model = build_model(recipe, registries)
    advice = "evaluate with the recipe the checkpoint was trained with"
    own = model.state_dict()
    shapes = [
        f"{k} {tuple(v.shape)} vs {tuple(own[k].shape)}"
        for k, v in doc["model"].items()
        if k in own and hasattr(v, "shape") and tuple(v.shape) != tuple(own[k].shape)
    ]
    if shapes:
        raise MprError(
            f"{checkpoint}: the weights do not fit the recipe's model ({len(shapes)} shape "
            f"mismatches, e.g. {'; '.join(shapes[:3])}); {advice}"
        )
    result = model.load_state_dict(doc["model"], strict=False)
    bad = list(result.missing_keys)[:3] + list(result.unexpected_keys)[:3]
    if bad:
        raise MprError(
            f"{checkpoint}: the weights do not fit the recipe's model ({len(result.missing_keys)}"
            f" missing, {len(result.unexpected_keys)} unexpected, e.g. {', '.join(bad)}); {advice}"
        )
    return model, recipe, doc


def plan_variants(
    settings: EvalSettings,
    representations: Mapping[str, Any],
    rotate: Sequence[float] | None,
    weather: Sequence[str | Mapping[str, Any]] | None,
) -> tuple[list[QueryVariant], list[str]]:
    """The clear row, then one per rotation angle, then one per weather model; and notes."""
    variants = [QueryVariant()]
    notes: list[str] = []
    seen = {""}
    for deg in settings.rotate if rotate is None else rotate:
        variant, note = rotation_variant(float(deg), representations)
        if note:
            notes.append(note)
        if variant.key not in seen:
            seen.add(variant.key)
            variants.append(variant)
    configs = list(settings.query_augmentations) + list(weather or [])
    for spec in configs:
        config = parse_weather(spec) if isinstance(spec, str) else dict(spec)
        if "name" not in config:
            raise RecipeError(f"query augmentation {config!r} needs a 'name' key")
        variant = weather_variant(config)
        if variant.key not in seen:
            seen.add(variant.key)
            variants.append(variant)
    return variants, notes


def write_queries_csv(result: VariantResult, db_ids: Sequence[str], path: Path, top_k: int) -> Path:
    """One line per query: id, position, correctness, first correct rank, top-k ids and
    squared distances."""
    k = min(top_k, result.neighbours.k) if top_k > 0 else result.neighbours.k
    idx = result.neighbours.indices[:, :k]
    dist = result.neighbours.distances[:, :k]
    hits = result.correct
    first = np.where(hits.any(axis=1), hits.argmax(axis=1) + 1, 0)
    db = np.asarray(list(db_ids) + [""], dtype=object)  # index -1 -> ""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(
            [
                "query_id",
                "x",
                "y",
                "has_positive",
                "correct_top1",
                "first_correct_rank",
                "top1_id",
                "top1_distance",
                "topk_ids",
                "topk_distances",
                "topk_correct",
            ]
        )
        for q, qid in enumerate(result.query_ids):
            writer.writerow(
                [
                    qid,
                    f"{result.query_xy[q, 0]:.3f}",
                    f"{result.query_xy[q, 1]:.3f}",
                    int(result.has_positive[q]),
                    int(hits[q, 0]),
                    int(first[q]) or "",
                    db[idx[q, 0]],
                    f"{dist[q, 0]:.6g}",
                    " ".join(db[idx[q]]),
                    " ".join(f"{d:.6g}" for d in dist[q]),
                    "".join("1" if c else "0" for c in hits[q, :k]),
                ]
            )
    return path


def _default_output(recipe: Mapping[str, Any], run_id: str | None) -> Path:
    train = recipe.get("train") or {}
    root = Path(str(train.get("output", "runs")))
    exp = str((recipe.get("tracking") or {}).get("experiment") or recipe.get("name") or "mpr")
    if run_id:
        return root / exp / run_id / "eval"
    return root / exp / f"eval-{time.strftime('%Y%m%d-%H%M%S')}"


def evaluate(
    recipe_data: Mapping[str, Any] | None = None,
    *,
    checkpoint: str | Path | None = None,
    model: Any = None,
    splits: Sequence[str] | None = None,
    rotate: Sequence[float] | None = None,
    weather: Sequence[str | Mapping[str, Any]] | None = None,
    compare_precision: bool = False,
    precision: str | None = None,
    device: str | None = None,
    output_dir: str | Path | None = None,
    track: bool = True,
    run_id: str | None = None,
    tracking_uri: str | None = None,
    log_checkpoint: bool = True,
    registries: Registries | None = None,
    progress: ProgressFactory | None = None,
) -> EvalReport:
    """Evaluate a model on the recipe's test splits.

    ``checkpoint`` (an mpr checkpoint) or ``model`` (a built ``PlaceRecognitionModel``) gives
    the weights; with neither, the recipe's freshly initialised model is evaluated (a note
    says so). ``rotate`` (degrees) and ``weather`` (``"fog:visibility=50"`` strings or
    augmentation configs) default to ``eval.rotate`` / ``eval.query_augmentations``.
    Results go to MLflow (a new run tagged ``mpr.kind=eval``, or ``run_id``'s run) unless
    ``track`` is False or the recipe disables tracking; a new eval run also gets the
    checkpoint file as an artifact (``checkpoint/``) unless ``log_checkpoint`` is False.
    """
    from ..devices import check_precision, prepare_model, resolve_device, seed_everything

    notes: list[str] = []
    doc: dict[str, Any] = {}
    if checkpoint is not None:
        if model is not None:
            raise MprError("give either a checkpoint or a model, not both")
        model, recipe, doc = load_model(recipe_data, checkpoint, registries)
    else:
        if recipe_data is None:
            raise MprError("evaluate() needs a recipe, a checkpoint or both")
        recipe = dict(recipe_data)
        if model is None:
            from ..model import build_model

            seed_everything(int(recipe.get("seed", 0)), deterministic=False)
            model = build_model(recipe, registries)
            notes.append("no checkpoint: evaluated the recipe's untrained (initial) model")
    settings = eval_settings(recipe)
    prec = check_precision(precision or recipe.get("precision"))
    precisions = [prec] + ([p for p in ("fp32", "bf16") if p != prec] if compare_precision else [])
    dev = resolve_device(device or recipe.get("device", "auto"))
    prepare_model(model, dev)
    from ..data.pipeline import DataPipeline, data_settings

    radius = data_settings(recipe).test_radius
    tests = test_splits(recipe, splits)

    from ..tracking import Tracker

    name = str(recipe.get("name") or "mpr")
    tags = {"mpr.kind": "eval"} if run_id is None else {"mpr.evaluated": "true"}
    tags["mpr.eval.precision"] = ",".join(precisions)
    if checkpoint is not None:
        tags["mpr.checkpoint"] = str(Path(checkpoint).resolve())
    if doc.get("run_id"):
        tags["mpr.train_run_id"] = str(doc["run_id"])
    tracker = Tracker(
        recipe,
        uri=tracking_uri,
        run_id=run_id,
        enabled=track,
        run_name=None if run_id else f"eval-{name}",
        tags=tags,
    )
    with tracker:
        out_dir = Path(output_dir) if output_dir else _default_output(recipe, tracker.run_id)
        out_dir.mkdir(parents=True, exist_ok=True)
        report = EvalReport(
            name,
            prec,
            [],
            list(tests),
            out_dir,
            notes=notes,
            checkpoint=str(checkpoint) if checkpoint else None,
            run_id=tracker.run_id,
        )
        for label, config in tests.items():
            pipeline = DataPipeline(recipe, config, registries)
            variants, vnotes = plan_variants(settings, pipeline.representations, rotate, weather)
            for n in vnotes:
                if n not in report.notes:
                    report.notes.append(n)
            _evaluate_split(
                report,
                label,
                pipeline,
                model,
                variants,
                precisions,
                settings,
                radius,
                dev,
                int(recipe.get("seed", 0)),
                registries,
                progress,
            )
        _save_outputs(report, tracker, settings)
        if checkpoint is not None and run_id is None and log_checkpoint:
            tracker.log_artifact(checkpoint, "checkpoint")
    return report


def _evaluate_split(
    report: EvalReport,
    label: str,
    pipeline: Any,
    model: Any,
    variants: list[QueryVariant],
    precisions: list[str],
    settings: EvalSettings,
    radius: float,
    device: Any,
    seed: int,
    registries: Registries | None,
    progress: ProgressFactory | None,
) -> None:
    from ..data.split import has_neighbour
    from ..inference import compute_descriptors

    split = pipeline.split
    db_ids = [f.id for f in split.database]
    q_ids = [f.id for f in split.test_query]
    if not db_ids or not q_ids:
        raise MprError(
            f"test split '{label}' has {len(db_ids)} database frames and {len(q_ids)} test "
            "queries; evaluation needs both"
        )
    db_xy = pipeline.positions(db_ids)
    q_xy = pipeline.positions(q_ids)
    wanted = list(settings.recall_at) or [1]
    pct = settings.recall_at_percent
    k = max([*wanted, percent_n(len(db_ids), pct) if pct > 0 else 1, settings.top_k_saved])
    reg = registries
    if reg is None and any(v.augmentations for v in variants):
        from ..plugins import get_registries

        reg = get_registries()

    def describe(what: str) -> ProgressCallback | None:
        return progress(f"{label} {what}") if progress else None

    def descriptors(source: Any, ids: list[str], what: str, prec: str) -> np.ndarray:
        return compute_descriptors(
            model, source, ids, settings.batch_size, device, prec, progress=describe(what)
        )

    for prec in precisions:
        suffix = "" if prec == precisions[0] else f" ({prec})"
        db_desc = descriptors(pipeline, db_ids, f"database{suffix}", prec)
        for variant in variants if prec == precisions[0] else variants[:1]:
            augs = [reg.augmentations.build(c) for c in variant.augmentations] if reg else []
            source = VariantImages(pipeline, variant, augs, seed)
            what = "queries" if variant.clear else f"queries {variant.label}"
            q_desc = descriptors(source, q_ids, what + suffix, prec)
            found = search(db_desc, q_desc, k, settings.index)
            metrics, correct = evaluate_matches(
                found.indices,
                found.distances,
                q_xy,
                db_xy,
                radius,
                wanted,
                pct,
                settings.thresholds,
            )
            result = VariantResult(
                split=label,
                variant=variant,
                precision=prec,
                primary_precision=prec == precisions[0],
                metrics=metrics,
                query_ids=q_ids,
                query_xy=q_xy,
                neighbours=found,
                correct=correct,
                has_positive=has_neighbour(q_xy, db_xy, radius),
            )
            name = "_".join(p for p in (label, result.key.replace(".", "_")) if p)
            result.csv_path = write_queries_csv(
                result,
                db_ids,
                report.output_dir / f"queries_{_safe(name)}.csv",
                settings.top_k_saved,
            )
            report.results.append(result)
    missing = int((~has_neighbour(q_xy, db_xy, radius)).sum())
    if missing:
        report.notes.append(
            f"{label}: {missing} of {len(q_ids)} test queries have no database frame within "
            f"{radius:g} m; they are left out of AR@N (max F1 counts them as negatives)"
        )
    report.database_xy[label] = db_xy


def _safe(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def _save_outputs(report: EvalReport, tracker: Any, settings: EvalSettings) -> None:
    """Plots, the JSON summary and every artifact; metrics to the tracker."""
    import json

    from . import plots

    db_xy = report.database_xy
    for split in report.splits:
        rows = [r for r in report.results if r.split == split]
        base = report.output_dir / _safe(split)
        report.artifacts.append(
            plots.plot_pr(rows, base.with_name(f"pr_{base.name}.png"), f"{report.name}: {split}")
        )
        report.artifacts.append(
            plots.plot_recall(
                rows, base.with_name(f"recall_{base.name}.png"), f"{report.name}: {split}"
            )
        )
        report.artifacts.append(
            plots.plot_trajectory(
                rows[0],
                db_xy[split],
                base.with_name(f"trajectory_{base.name}.png"),
                f"{report.name}: {split} top-1",
            )
        )
    report.artifacts.extend(r.csv_path for r in report.results if r.csv_path)
    summary = report.output_dir / "metrics.json"
    summary.write_text(json.dumps(report.to_dict(), indent=1, default=str))
    report.artifacts.append(summary)
    tracker.log_metrics(report.metrics())
    for path in report.artifacts:
        tracker.log_artifact(path, "eval")
