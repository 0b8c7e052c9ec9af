"""``mpr compare``: MLflow runs side by side, sorted by a metric, with only the params that
differ between them (so an ablation reads at a glance).

Without an experiment name the experiment of the most recently started run is shown;
``"*"`` compares the runs of every experiment.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ..tracking import TrackingError, get_client, resolve_uri

MAIN_METRICS: tuple[str, ...] = ("eval.ar1", "eval.ar5", "eval.ar10", "eval.max_f1")
ALL_EXPERIMENTS = "*"


@dataclass
class RunRow:
    """One run: identity, status, metrics and params."""

    run_id: str
    name: str
    experiment: str
    status: str
    start_time: int
    metrics: dict[str, float]
    params: dict[str, str]


@dataclass
class Comparison:
    """Runs sorted by ``metric`` (descending; runs without it last)."""

    metric: str
    experiments: list[str]
    runs: list[RunRow]
    metric_columns: list[str] = field(default_factory=list)
    differing_params: list[str] = field(default_factory=list)

    def header(self) -> list[str]:
        return [
            "run",
            "run_id",
            "experiment",
            "status",
            *self.metric_columns,
            *self.differing_params,
        ]

    def records(self) -> list[list[Any]]:
        """Header-ordered values per run (metrics as floats or None, params as strings)."""
        out = []
        for r in self.runs:
            row: list[Any] = [r.name, r.run_id, r.experiment, r.status]
            row += [r.metrics.get(m) for m in self.metric_columns]
            row += [r.params.get(p, "") for p in self.differing_params]
            out.append(row)
        return out


def differing(params: Sequence[dict[str, str]]) -> list[str]:
    """Keys whose value is not the same in every run (missing counts as a value), sorted."""
    keys = sorted({k for p in params for k in p})
    return [k for k in keys if len({p.get(k) for p in params}) > 1]


def _experiments(client: Any, experiment: str | None) -> list[Any]:
    from mlflow.entities import ViewType

    every: list[Any] = []
    token = None
    while True:
        page = client.search_experiments(
            view_type=ViewType.ACTIVE_ONLY, max_results=1000, page_token=token
        )
        every.extend(page)
        token = page.token
        if not token:
            break
    if experiment == ALL_EXPERIMENTS:
        return every
    if experiment:
        exp = client.get_experiment_by_name(experiment)
        if exp is None:
            names = ", ".join(sorted(e.name for e in every)) or "none"
            raise TrackingError(f"no MLflow experiment '{experiment}'; experiments: {names}")
        return [exp]
    latest = client.search_runs(
        [e.experiment_id for e in every], max_results=1, order_by=["attributes.start_time DESC"]
    )
    if not latest:
        raise TrackingError("no MLflow runs found; train or evaluate a recipe first")
    return [client.get_experiment(latest[0].info.experiment_id)]


def compare_runs(
    experiment: str | None = None,
    metric: str = "eval.ar1",
    filter_string: str = "",
    tracking_uri: str | None = None,
    max_runs: int = 1000,
) -> Comparison:
    """The runs of ``experiment`` matching the MLflow ``filter_string``
    (e.g. ``params.train.lr = '5e-05'``), sorted by ``metric``."""
    client = get_client(resolve_uri(None, tracking_uri))
    exps = _experiments(client, experiment)
    names = {e.experiment_id: e.name for e in exps}
    runs: list[RunRow] = []
    token = None
    try:
        while len(runs) < max_runs:
            page = client.search_runs(
                list(names),
                filter_string=filter_string,
                max_results=min(max_runs, 1000),
                page_token=token,
            )
            for run in page:
                runs.append(
                    RunRow(
                        run_id=run.info.run_id,
                        name=run.info.run_name or "",
                        experiment=names.get(run.info.experiment_id, ""),
                        status=run.info.status,
                        start_time=int(run.info.start_time or 0),
                        metrics=dict(run.data.metrics),
                        params=dict(run.data.params),
                    )
                )
            token = page.token
            if not token:
                break
    except TrackingError:
        raise
    except Exception as exc:  # MLflow reports a bad filter string as MlflowException
        raise TrackingError(f"cannot search runs (filter {filter_string!r}): {exc}") from exc

    def sort_key(r: RunRow) -> tuple[int, float, int]:
        value = r.metrics.get(metric)
        missing = value is None or math.isnan(value)
        return (1 if missing else 0, 0.0 if missing else -float(value), -r.start_time)

    runs.sort(key=sort_key)
    present = {m for r in runs for m in r.metrics}
    columns = [metric] + [m for m in MAIN_METRICS if m != metric and m in present]
    return Comparison(
        metric=metric,
        experiments=sorted(names.values()),
        runs=runs,
        metric_columns=columns,
        differing_params=differing([r.params for r in runs]) if len(runs) > 1 else [],
    )
