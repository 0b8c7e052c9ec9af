"""AR@1 of a trained model's descriptor as one branch's weight changes, per query condition.

Usage (from the folder the recipe's data paths are relative to)::

    python scripts/branch_weight_sweep.py CHECKPOINT [--branch fusion] \
        [--weights 0,0.125,0.25,0.5,1] [--split town] \
        [--condition clear --condition fog:visibility=30 --condition snow:rate=1] \
        [--threads 1] [--json out.json]

The branch descriptors of the database and of the queries under each condition are computed
once; the final descriptor is then rebuilt for every weight (the branch's unit descriptor
times the weight, the other parts with their recipe weights) and searched with the recipe's
retriever. A row is what ``mpr eval --set branches.<name>.weight=W`` reports for the
checkpoint (training ignores branch weights, so no training is needed to change one); weight
0 leaves the other parts alone. A recipe's query gates (``branches.<name>.gate``) are not
applied: every row is an ungated search, and a note says so. Where the recipe sets
``eval.database_rotations``, the turned database copies are described and searched as
``mpr eval`` does (each database frame counts at its nearest copy). It prints a Markdown
table; ``--json`` also writes the numbers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np


def parse_weights(text: str) -> list[float]:
    try:
        weights = [float(w) for w in text.split(",") if w.strip()]
    except ValueError:
        raise SystemExit(f"--weights {text!r}: expected numbers separated by commas") from None
    if not weights or any(w < 0 for w in weights):
        raise SystemExit(f"--weights {text!r}: expected numbers of at least 0")
    return weights


def sweep(args: argparse.Namespace) -> dict[str, Any]:
    import torch

    from mpr.data.pipeline import DataPipeline
    from mpr.data.split import has_neighbour
    from mpr.evaluation.loading import load_model
    from mpr.evaluation.metrics import evaluate_matches
    from mpr.evaluation.retrieval import merge_copies
    from mpr.evaluation.variants import (
        QueryVariant,
        database_copies,
        database_turns,
        parse_weather,
        variant_memo_key,
        variant_view,
        weather_variant,
    )
    from mpr.inference import compute_branch_descriptors
    from mpr.plugins import get_registries
    from mpr.retrievers import build_retriever, chosen_retriever
    from mpr.views import ViewImages, remembered_views

    torch.set_num_threads(args.threads)
    model, spec, _ = load_model(None, args.checkpoint, get_registries())
    parts = list(spec.descriptor_parts)
    if args.branch not in parts:
        raise SystemExit(f"--branch {args.branch!r} is not a part of the descriptor; parts: "
                         f"{', '.join(parts)}")
    if args.split not in spec.data.test:
        raise SystemExit(f"--split {args.split!r} is not in data.test; valid: "
                         f"{', '.join(spec.data.test)}")
    if spec.gates:
        print(f"note: the query gate of {', '.join(spec.gates)} is not applied here: every row "
              "is an ungated search (mpr eval applies it)", file=sys.stderr)
    pipeline = DataPipeline(spec, spec.data.test[args.split].to_mapping())
    db_ids = [f.id for f in pipeline.split.database]
    q_ids = [f.id for f in pipeline.split.test_query]
    db_xy, q_xy = pipeline.positions(db_ids), pipeline.positions(q_ids)
    radius = spec.data.settings.test_radius
    fixed = {p: spec.branches[p].weight for p in parts}
    retriever = build_retriever(spec.registries, chosen_retriever(spec.eval))  # as mpr eval

    def branch_descriptors(source: Any, ids: list[str]) -> dict[str, np.ndarray]:
        return compute_branch_descriptors(model, source, ids, spec.eval.batch_size, "cpu",
                                          "fp32", keys=parts)

    def combined(desc: dict[str, np.ndarray], weight: float) -> np.ndarray:
        return np.concatenate([desc[p] * (weight if p == args.branch else fixed[p])
                               for p in parts], axis=1)

    turns, notes = database_turns(spec.eval, pipeline.renderer)
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    copies = [branch_descriptors(source, db_ids) for _, source in
              database_copies(pipeline, turns, spec.registries, int(spec.run.seed))]
    database = {p: np.concatenate([c[p] for c in copies]) for p in parts}
    rows: dict[str, dict[str, float]] = {}
    with remembered_views():
        for text in args.condition or ["clear"]:
            if text == "clear":
                variant, source = QueryVariant(), pipeline
            else:
                variant = weather_variant(parse_weather(text))
                source = ViewImages(pipeline, variant_view(variant, spec.registries),
                                    int(spec.run.seed), memo_key=variant_memo_key(variant))
            queries = branch_descriptors(source, q_ids)
            rows[text] = {}
            for weight in args.weights:
                found = retriever.search(combined(database, weight), combined(queries, weight),
                                         len(copies))
                found = merge_copies(found, len(db_ids), 1)
                metrics, _ = evaluate_matches(found.indices, found.distances, q_xy, db_xy,
                                              radius, [1])
                rows[text][f"{weight:g}"] = float(metrics.recall[1])
            print(f"{text}: " + ", ".join(f"{w} -> {v:.2f}" for w, v in rows[text].items()),
                  file=sys.stderr, flush=True)
    missing = int((~has_neighbour(q_xy, db_xy, radius)).sum())
    return {"checkpoint": str(args.checkpoint), "branch": args.branch, "split": args.split,
            "database_rotations": [float(d) for d in spec.eval.database_rotations],
            "queries": len(q_ids), "queries_without_positive": missing,
            "weights": [f"{w:g}" for w in args.weights], "ar1": rows}


def markdown(result: dict[str, Any]) -> str:
    weights = result["weights"]
    lines = [f"AR@1 (%) by weight of the `{result['branch']}` branch "
             f"({result['split']}, {result['queries']} queries)", "",
             "| condition | " + " | ".join(f"w = {w}" for w in weights) + " |",
             "| --- |" + " ---: |" * len(weights)]
    for condition, values in result["ar1"].items():
        lines.append(f"| {condition} | " + " | ".join(f"{values[w]:.2f}" for w in weights) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", type=Path, help="an mpr checkpoint (its recipe is used)")
    parser.add_argument("--branch", default="fusion", help="the descriptor part to weight")
    parser.add_argument("--weights", type=parse_weights, default=parse_weights("0,0.25,0.5,1"),
                        help="comma-separated weights (default 0,0.25,0.5,1)")
    parser.add_argument("--split", default="town", help="the data.test split")
    parser.add_argument("--condition", action="append",
                        help="clear or a weather model, e.g. fog:visibility=30 (repeatable)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", type=Path, help="also write the numbers here")
    args = parser.parse_args(argv)
    result = sweep(args)
    print(markdown(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
