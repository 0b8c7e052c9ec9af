"""``mpr eval`` as a Python API: descriptors, retrieval, metrics, plots, CSVs and MLflow.

``evaluate(spec, checkpoint=...)`` evaluates every test split of ``data.test`` (or the ones
asked for): database and test-query descriptors are computed batch by batch
(``mpr.inference.compute_descriptors``), the queries are retrieved in the database with FAISS,
and AR@N / max F1 / PR-AUC are computed against positions (``data.test_radius``). Extra rows
come from query rotations, weather models on the queries and, with ``compare_precision``, the
other numeric precision (``variants``). Results are :class:`EvalReport` (``results``); files
are written by ``outputs``. See ``docs/evaluation.md`` for the protocol and the metric names.
"""

from __future__ import annotations

import contextlib
import functools
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..components import ProgressCallback
from ..errors import MprError, RecipeError
from ..registry import Registries
from ..retrievers import build_retriever, chosen_retriever
from ..spec import Component, RunSpec
from ..views import ViewImages, shared_views
from .descriptor_memo import Network, active_memo, memo_descriptors, network_of
from .loading import load_model
from .metrics import evaluate_matches, percent_n
from .outputs import OutputFolder, save_outputs, write_results
from .query_gate import apply_gates, fit_gates, sensor_profiles
from .results import EvalReport, VariantResult
from .retrieval import merge_copies
from .variants import (
    QueryVariant,
    database_copies,
    database_turns,
    plan_variants,
    variant_memo_key,
    variant_view,
)

if TYPE_CHECKING:  # pragma: no cover
    from ..fastpath import PrecisionChoice

ProgressFactory = Callable[[str], ProgressCallback]
"""Given a description ("BS database"), returns the (done, total) callback of a new bar."""

TABLE_METRICS: tuple[str, ...] = ("ar1", "ar5", "ar10", "max_f1")
LOGGED: tuple[str, ...] = ("max_f1", "pr_auc", "queries", "queries_without_positive")


def test_splits(spec: RunSpec, wanted: Sequence[str] | None = None) -> dict[str, Component]:
    """{label: dataset config} of ``data.test`` (only ``wanted`` ones when given)."""
    tests = spec.data.test
    if not tests:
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


def default_output(spec: RunSpec, run_id: str | None) -> Path:
    """``<train.output>/<experiment>/<run id>/eval``, or ``.../eval-<time>`` without a run."""
    root = Path(str(spec.train.output))
    if run_id:
        return root / spec.experiment / run_id / "eval"
    return root / spec.experiment / f"eval-{time.strftime('%Y%m%d-%H%M%S')}"


def evaluate(
    spec: RunSpec | None = None,
    *,
    checkpoint: str | Path | None = None,
    model: Any = None,
    registries: Registries | None = None,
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
    progress: ProgressFactory | None = None,
) -> EvalReport:
    """Evaluate a model on the spec's test splits.

    ``checkpoint`` (an mpr checkpoint) or ``model`` (a built ``PlaceRecognitionModel``) gives
    the weights; with neither, the spec's freshly initialised model is evaluated (a note says
    so). Without a spec the checkpoint's own recipe is used (checked with ``registries``).
    ``rotate`` (degrees) and ``weather`` (``"fog:visibility=50"`` strings or augmentation
    configs) default to ``eval.rotate`` / ``eval.query_augmentations``. Results go to MLflow
    (a new run tagged ``mpr.kind=eval``, or ``run_id``'s run) unless ``track`` is False or the
    recipe disables tracking; a new eval run also gets the checkpoint file as an artifact
    (``checkpoint/``) unless ``log_checkpoint`` is False. The output folder receives its files
    only when the evaluation succeeded (``outputs``).
    """
    from ..devices import check_precision, prepare_model, resolve_device, seed_everything

    notes: list[str] = []
    doc: dict[str, Any] = {}
    if checkpoint is not None:
        if model is not None:
            raise MprError("give either a checkpoint or a model, not both")
        model, spec, doc = load_model(spec, checkpoint, registries)
    else:
        if spec is None:
            raise MprError("evaluate() needs a run spec, a checkpoint or both")
        if model is None:
            from ..model import build_model

            seed_everything(int(spec.run.seed), deterministic=False)
            model = build_model(spec)
            notes.append("no checkpoint: evaluated the recipe's untrained (initial) model")
    settings = spec.eval
    requested = check_precision(precision or spec.run.precision)
    dev = resolve_device(device or spec.run.device)
    prepare_model(model, dev)
    # inside remembered_descriptors: the weights are hashed once for the memo's keys
    network = network_of(model, spec) if active_memo() is not None else None
    from ..data.pipeline import DataPipeline

    tests = test_splits(spec, splits)
    pipelines: dict[str, Any] = {}  # built once; the first split's early for precision: auto
    if requested == "auto":
        first = next(iter(tests))
        pipelines[first] = DataPipeline(spec, tests[first].to_mapping())
        choice = auto_precision(model, pipelines[first], dev)
    else:
        choice = fixed_precision(requested, dev)
    prec = choice.precision
    precisions = [prec] + ([p for p in ("fp32", "bf16") if p != prec] if compare_precision else [])

    from ..tracking import Tracker

    name = spec.name
    tags = {"mpr.kind": "eval"} if run_id is None else {"mpr.evaluated": "true"}
    tags["mpr.eval.precision"] = ",".join(precisions)
    tags["mpr.eval.precision_reason"] = choice.reason
    tags["mpr.eval.retriever"] = str(chosen_retriever(settings)["name"])
    if checkpoint is not None:
        tags["mpr.checkpoint"] = str(Path(checkpoint).resolve())
    if doc.get("run_id"):
        tags["mpr.train_run_id"] = str(doc["run_id"])
    tracker = Tracker(
        spec.to_mapping(),
        uri=tracking_uri,
        experiment=spec.experiment,
        run_id=run_id,
        enabled=track,
        run_name=None if run_id else f"eval-{name}",
        tags=tags,
    )
    with tracker:
        out_dir = Path(output_dir) if output_dir else default_output(spec, tracker.run_id)
        folder = OutputFolder(out_dir)
        report = EvalReport(
            name,
            prec,
            [],
            list(tests),
            out_dir,
            notes=notes,
            checkpoint=str(checkpoint) if checkpoint else None,
            run_id=tracker.run_id,
            precision_requested=choice.requested,
            precision_reason=choice.reason,
            retriever=chosen_retriever(settings),
        )
        db_ids: dict[str, list[str]] = {}
        # a gate reads the queries' images again: keep rendered views for it
        with folder.open(), shared_views() if spec.gates else contextlib.nullcontext():
            for label, config in tests.items():
                pipeline = pipelines.pop(label, None)
                if pipeline is None:
                    pipeline = DataPipeline(spec, config.to_mapping())
                variants, vnotes = plan_variants(settings, pipeline.renderer, rotate, weather)
                for n in vnotes:
                    if n not in report.notes:
                        report.notes.append(n)
                db_ids[label] = _evaluate_split(
                    report, label, pipeline, model, variants, precisions, spec, dev, progress,
                    network,
                )
            write_results(report, folder, db_ids, settings.top_k_saved)
            save_outputs(report, folder, tracker)
        if checkpoint is not None and run_id is None and log_checkpoint:
            tracker.log_artifact(checkpoint, "checkpoint")
    return report


def fixed_precision(precision: str, device: Any) -> PrecisionChoice:
    """The choice for an explicit ``fp32`` / ``bf16`` (saying when bf16 will be slow)."""
    from ..fastpath import PrecisionChoice, bf16_support

    reason = f"{precision} asked for"
    if precision == "bf16":
        supported, why = bf16_support(device)
        reason += "" if supported else f", but {why}"
    return PrecisionChoice(precision, precision, reason)


def auto_precision(model: Any, pipeline: Any, device: Any) -> PrecisionChoice:
    """``precision: auto`` decided once for the whole evaluation, by ``mpr.fastpath`` on the
    first database frames of ``pipeline`` (up to ``fastpath.CHECK_FRAMES``), so that every
    database and query descriptor is computed at the same precision. Under torchrun the main
    process decides for every process."""
    from .. import distributed
    from ..fastpath import CHECK_FRAMES, PrecisionChoice, decide_auto_precision

    ids = [f.id for f in pipeline.split.database[:CHECK_FRAMES]]
    if not ids:  # nothing to check on; the split is refused with its own error later
        choice = PrecisionChoice("auto", "fp32", "no database frame to check bf16 on")
    else:
        choice = decide_auto_precision(model, device, pipeline.images(ids))
    return distributed.broadcast_object(choice, "sharing the precision choice")


def _evaluate_split(
    report: EvalReport,
    label: str,
    pipeline: Any,
    model: Any,
    variants: list[QueryVariant],
    precisions: list[str],
    spec: RunSpec,
    device: Any,
    progress: ProgressFactory | None,
    network: Network | None = None,
) -> list[str]:
    """Every variant row of one split into ``report``; returns the split's database ids.

    With ``network`` (the model's, inside ``remembered_descriptors``) descriptors computed
    before in this process for the same network, images, frames and settings are reused.
    """
    from ..data.split import has_neighbour
    from ..inference import compute_descriptors

    settings, radius = spec.eval, spec.data.settings.test_radius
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

    def describe(what: str) -> ProgressCallback | None:
        return progress(f"{label} {what}") if progress else None

    def descriptors(source: Any, ids: list[str], what: str, prec: str) -> np.ndarray:
        """Under torchrun each process computes its part; every process gets all rows."""
        from .. import distributed

        def gather(compute: Callable[[list[str]], np.ndarray]) -> np.ndarray:
            return distributed.gather_rows(ids, compute, f"{label} {what}")

        if network is not None:
            found = memo_descriptors(network, model, source, ids, settings.batch_size, device,
                                     prec, gather, lambda: describe(what))
            if found is not None:
                return found

        def compute(some: list[str]) -> np.ndarray:
            return compute_descriptors(
                model, source, some, settings.batch_size, device, prec, progress=describe(what)
            )

        return gather(compute)

    retriever = build_retriever(spec.registries, chosen_retriever(settings))
    gates, columns = fit_gates(spec, pipeline, model, db_ids, device)
    profiles: dict[tuple[str, str], np.ndarray] = {}

    def query_profiles(what: str, source: Any, sensor: str) -> np.ndarray:
        """The range profiles of ``sensor``'s images of the queries ``what`` (a variant's),
        read once for every precision that searches them."""
        if (what, sensor) not in profiles:
            profiles[what, sensor] = sensor_profiles(source, sensor, q_ids)
        return profiles[what, sensor]

    turns, turn_notes = database_turns(settings, pipeline.renderer)
    report.notes.extend(n for n in turn_notes if n not in report.notes)
    copies = 1 + len(turns)
    for prec in precisions:
        suffix = "" if prec == precisions[0] else f" ({prec})"
        # with turns every database frame is also described turned: its best copy counts
        parts = [descriptors(source, db_ids, f"database{what}{suffix}", prec)
                 for what, source in database_copies(pipeline, turns, spec.registries,
                                                     int(spec.run.seed))]
        db_desc = parts[0] if len(parts) == 1 else np.concatenate(parts)
        for variant in variants if prec == precisions[0] else variants[:1]:
            view = variant_view(variant, spec.registries)
            source = ViewImages(pipeline, view, int(spec.run.seed),
                                memo_key=variant_memo_key(variant))
            what = "queries" if variant.clear else f"queries {variant.label}"
            q_desc = descriptors(source, q_ids, what + suffix, prec)
            if gates:
                shares = apply_gates(q_desc, gates, columns, functools.partial(
                    query_profiles, what, source))
                report.notes.extend(
                    f"{label} {what}{suffix}: {shares[g.branch]:.1%} of the queries gated "
                    f"({g.branch} weight x {g.spec.low:g})"
                    for g in gates if shares[g.branch] > 0)
            found = retriever.search(db_desc, q_desc, k * copies)
            if copies > 1:
                found = merge_copies(found, len(db_ids), k)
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
            report.results.append(VariantResult(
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
            ))
    missing = int((~has_neighbour(q_xy, db_xy, radius)).sum())
    if missing:
        report.notes.append(
            f"{label}: {missing} of {len(q_ids)} test queries have no database frame within "
            f"{radius:g} m; they are left out of AR@N (max F1 counts them as negatives)"
        )
    report.database_xy[label] = db_xy
    return db_ids
