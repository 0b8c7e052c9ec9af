"""Query gates (``branches.<name>.gate``): a branch's retrieval weight lowered for the queries
whose sensor looks degraded.

In dense fog or snow a LiDAR sees little beyond a few tens of metres, or sees the flakes near
it: the fusion half of an LRFusionPR descriptor then matches the wrong places, while the radar
half is unchanged. A gate tells such queries from the map's own frames by the sensor's range
profile: the image's total per row (a polar image's rows are range rings, its columns
azimuth, so the profile does not change with the heading). The database's mean profile is the
reference; the threshold is the ``percentile`` of the database frames' own cosines to it. A
query whose cosine falls below the threshold is searched with the branch's part times
``low``; the database and the other queries keep the branch's weight. Nothing is trained: the
gate is fitted on the database being searched, in the evaluation that searches it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import RecipeError
from ..spec import GateSpec

BATCH = 64


def range_profiles(images: np.ndarray) -> np.ndarray:
    """N x rows float64: each image's total per row (B x C x rows x columns in)."""
    x = np.asarray(images, dtype=np.float64)
    if x.ndim != 4:
        raise ValueError(f"expected B x C x H x W images, got shape {x.shape}")
    return x.sum(axis=(1, 3))


def _cosines(profiles: np.ndarray, reference: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(profiles, axis=1) * float(np.linalg.norm(reference))
    dots = profiles @ reference
    return np.divide(dots, norms, out=np.zeros_like(dots), where=norms > 0)


@dataclass(frozen=True)
class FittedGate:
    """A gate fitted on one database: its reference profile and cosine threshold."""

    branch: str
    spec: GateSpec
    reference: np.ndarray
    threshold: float

    def health(self, profiles: np.ndarray) -> np.ndarray:
        """The cosine of each profile to the database's mean profile."""
        return _cosines(profiles, self.reference)

    def factors(self, profiles: np.ndarray) -> np.ndarray:
        """N float32: 1 for a query that looks like the database, ``low`` for one that does
        not."""
        healthy = self.health(profiles) >= self.threshold
        return np.where(healthy, 1.0, self.spec.low).astype(np.float32)


def fit_gate(branch: str, spec: GateSpec, database_profiles: np.ndarray) -> FittedGate:
    """The gate of ``branch`` for a database whose range profiles are given."""
    if len(database_profiles) == 0:
        raise ValueError("a gate needs at least one database frame to be fitted on")
    reference = database_profiles.mean(axis=0)
    threshold = float(np.percentile(_cosines(database_profiles, reference), spec.percentile))
    return FittedGate(branch, spec, reference, threshold)


def sensor_profiles(source: Any, sensor: str, ids: Sequence[str]) -> np.ndarray:
    """The range profiles of ``sensor``'s images of frames ``ids`` from an image source
    (``source.images(batch_ids)``), batch by batch."""
    out = [range_profiles(source.images(list(ids[i : i + BATCH]))[sensor])
           for i in range(0, len(ids), BATCH)]
    return np.concatenate(out) if out else np.zeros((0, 0))


def check_polar(branch: str, sensor: str, representation: Any) -> None:
    """A gate reads rows as range rings: the sensor's image must be polar (its columns a full
    turn of azimuth, ``rotation_step``)."""
    if getattr(representation, "rotation_step", None) is None:
        raise RecipeError(
            f"branches.{branch}.gate.sensor: sensor '{sensor}' has a representation without "
            f"azimuth columns ({type(representation).__name__}); a gate reads the rows of a "
            "polar image as range rings (use a polar representation, e.g. polar_bev)"
        )


def part_columns(parts: Sequence[str], dims: dict[str, int]) -> dict[str, slice]:
    """{part: its columns in the final descriptor}, the parts concatenated in order."""
    out, start = {}, 0
    for p in parts:
        out[p] = slice(start, start + dims[p])
        start += dims[p]
    return out


def apply_gates(queries: np.ndarray, gates: Sequence[FittedGate],
                columns: dict[str, slice],
                profiles: Callable[[str], np.ndarray]) -> dict[str, float]:
    """Scale each gated branch's columns of ``queries`` (in place) by the gate's factors;
    returns {branch: share of the queries gated}. ``profiles(sensor)`` gives the queries'
    range profiles of that sensor."""
    shares: dict[str, float] = {}
    for gate in gates:
        factors = gate.factors(profiles(gate.spec.sensor))
        if len(factors) != len(queries):
            raise ValueError(f"{len(factors)} gate factors for {len(queries)} queries")
        queries[:, columns[gate.branch]] *= factors[:, None]
        shares[gate.branch] = float(np.mean(factors < 1.0)) if len(factors) else 0.0
    return shares


def fit_gates(spec: Any, pipeline: Any, model: Any, db_ids: Sequence[str],
              device: Any) -> tuple[list[FittedGate], dict[str, slice]]:
    """The spec's gates fitted on the database frames ``db_ids`` of ``pipeline`` (as they are,
    unturned), and the columns of every descriptor part; ([], {}) without gates."""
    from ..inference import compute_branch_descriptors

    wanted = spec.gates
    if not wanted:
        return [], {}
    parts = list(spec.descriptor_parts)
    for branch, gate in wanted.items():
        if branch not in parts:
            raise RecipeError(f"branches.{branch}.gate: branch '{branch}' is not a part of the "
                              f"descriptor ({', '.join(parts)}); a gate weights a part")
        check_polar(branch, gate.sensor, pipeline.renderer.representations[gate.sensor])
    probe = compute_branch_descriptors(model, pipeline, list(db_ids[:1]), 1, device, "fp32",
                                       keys=parts)
    columns = part_columns(parts, {p: int(v.shape[1]) for p, v in probe.items()})
    cache: dict[str, np.ndarray] = {}
    gates = []
    for branch, gate in wanted.items():
        if gate.sensor not in cache:
            cache[gate.sensor] = sensor_profiles(pipeline, gate.sensor, list(db_ids))
        gates.append(fit_gate(branch, gate, cache[gate.sensor]))
    return gates, columns
