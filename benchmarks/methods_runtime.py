"""Runtime of every method recipe: descriptor extraction, retrieval, parameters and GFLOPs.

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/methods_runtime.py \\
        [RECIPE ...] [--database 10000] [--queries 50] [--iters 20] [--warmup 3] \\
        [--threads 1] [--json] [--out docs/results/methods_runtime.md]

Recipes: every ``methods/*`` recipe of the catalog plus ``quickstart/fusion``,
``quickstart/lidar_only`` and ``quickstart/radar_only`` (or the ones named). For each, on the
CPU in fp32 with ``--threads`` torch threads:

- **extraction** (ms/frame): ``mpr.load(recipe).describe(sample)`` at batch 1 on one
  synthetic raw frame of the recipe dataset's sensor sizes (the representations render it, the
  untrained network describes it); the median of ``--iters`` runs after ``--warmup``; the
  rendering alone and the network alone (``describe_images``) are timed the same way;
- **retrieval** (ms/query): ``PlaceDatabase.query`` of one descriptor at a time, ``k`` as
  ``mpr eval`` asks for (the largest ``eval.recall_at`` / ``top_k_saved``), against a database
  of ``--database`` synthetic L2-normalised descriptors, searched by the retriever ``mpr
  eval`` uses for the recipe (:func:`mpr.retrievers.chosen_retriever`); the median over
  ``--queries`` queries after two warm-up queries (building the database is not timed);
  **batched**: the same queries in one ``query_batch`` call (median of 3 after 1), per query,
  which is how ``mpr eval`` searches (a retriever that prepares the whole database per call,
  such as RaPlace's FFT, pays that once per batch);
- **parameters** and **GFLOPs** per frame: ``mpr.summary.summarize`` (the multiply-accumulate
  count ``mpr model bench`` reports; GFLOPs = 2 x MACs / 1e9). It counts the network only;
  for a method without parameters (the whole method is its rendering and its search) GFLOPs
  is ``n/a``.

Synthetic raw frames (``SENSOR_SIZES``): MulRan-format recipes (the quickstart town and the
methods built on it) get an Ouster OS1-64 sweep (64 x 1024 points within 100 m) and a
Navtech scan (400 azimuths x 3360 bins of 0.0596 m, ``mpr.bench.SYNTHETIC_SCAN``); nuScenes
recipes a 32-beam LIDAR_TOP sweep (34 720 points) and five radars x 7 sweeps (3 500 points
with nuScenes' radar fields: ``rcs``, compensated velocities, ...).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mpr.bench import SYNTHETIC_SCAN, time_calls
from mpr.errors import MprError
from mpr.frames import PointCloud, PolarScan, SensorData
from mpr.placedb import PlaceDatabase
from mpr.registry import Registries
from mpr.retrievers import chosen_retriever
from mpr.spec import RunSpec

QUICKSTART: tuple[str, ...] = (
    "quickstart/fusion",
    "quickstart/lidar_only",
    "quickstart/radar_only",
)
#: dataset name -> {dataset sensor: (kind, size)}; kinds: points, radar_points, polar_scan.
SENSOR_SIZES: dict[str, dict[str, tuple[str, int]]] = {
    "mulran": {"lidar": ("points", 64 * 1024), "radar": ("polar_scan", SYNTHETIC_SCAN[0])},
    "nuscenes": {"lidar": ("points", 32 * 1085), "radar": ("radar_points", 5 * 7 * 100)},
}
#: nuScenes' radar point fields (``mpr_nuscenes.sweeps.RADAR_OUT_FIELDS``).
RADAR_FIELDS: tuple[str, ...] = (
    "x", "y", "z", "rcs", "vx", "vy", "vx_comp", "vy_comp",
    "dyn_prop", "ambig_state", "invalid_state", "pdh0", "time_lag", "channel",
)  # fmt: skip
COLUMNS: tuple[tuple[str, str], ...] = (
    ("recipe", "recipe"),
    ("sensors", "input"),
    ("descriptor_dim", "D"),
    ("retriever", "retriever"),
    ("parameters", "params"),
    ("gflops", "GFLOPs"),
    ("render_ms", "render ms"),
    ("network_ms", "network ms"),
    ("extract_ms", "extract ms/frame"),
    ("query_ms", "retrieval ms/query"),
    ("batch_query_ms", "batched ms/query"),
)


@dataclass
class RuntimeRow:
    """One recipe's measurements (times are medians in milliseconds)."""

    recipe: str
    sensors: str  # "lidar: points 65536" ...
    descriptor_dim: int
    retriever: str
    parameters: int
    macs: int  # per frame, the network only
    gflops: float | None  # None: no network to count (a method without parameters)
    render_ms: float
    network_ms: float
    extract_ms: float
    query_ms: float
    batch_query_ms: float  # all queries in one query_batch call, per query
    database: int
    queries: int
    k: int
    threads: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def method_recipes() -> list[str]:
    """Every ``methods/*`` recipe of the catalog, then the quickstart ones."""
    from mpr.recipe_library import recipe_catalog

    methods = sorted(n for n in recipe_catalog().entries if n.startswith("methods/"))
    return [*methods, *QUICKSTART]


def _dataset_name(spec: RunSpec) -> str:
    configs = list(spec.data.test.values()) or ([spec.data.train] if spec.data.train else [])
    return configs[0].name if configs else ""


def sensor_data(kind: str, size: int, rng: np.random.Generator) -> SensorData:
    """A synthetic raw frame of one sensor: ``points`` (x, y, z, intensity within 100 m),
    ``radar_points`` (nuScenes' radar fields, within 80 m, a third of them moving) or
    ``polar_scan`` (``size`` azimuths of 8-bit power, ``mpr.bench.SYNTHETIC_SCAN`` bins)."""
    if kind == "polar_scan":
        _, bins, resolution = SYNTHETIC_SCAN
        power = rng.integers(0, 256, (size, bins), dtype=np.uint8)
        return PolarScan(power, resolution, np.arange(size) * (2 * math.pi / size))
    reach = 100.0 if kind == "points" else 80.0
    r = reach * np.sqrt(rng.random(size))
    az = rng.uniform(-math.pi, math.pi, size)
    xyz = [r * np.cos(az), r * np.sin(az), rng.uniform(-2.0, 4.0, size)]
    if kind == "points":
        cols = np.stack([*xyz, rng.uniform(0.0, 255.0, size)], axis=1)
        return PointCloud(cols.astype(np.float32), ("x", "y", "z", "intensity"))
    if kind != "radar_points":
        raise MprError(
            f"unknown synthetic sensor kind '{kind}'; valid: points, radar_points, polar_scan"
        )
    cols = np.zeros((size, len(RADAR_FIELDS)), dtype=np.float32)
    cols[:, 0], cols[:, 1], cols[:, 2] = xyz
    cols[:, 3] = rng.uniform(-5.0, 30.0, size)  # rcs (dBsm)
    moving = rng.random(size) < 1 / 3
    speed = np.where(moving, rng.uniform(1.0, 15.0, size), rng.normal(0.0, 0.1, size))
    cols[:, 6], cols[:, 7] = speed * np.cos(az), speed * np.sin(az)  # vx_comp, vy_comp
    cols[:, 4], cols[:, 5] = cols[:, 6], cols[:, 7]
    cols[:, 13] = rng.integers(0, 5, size)
    return PointCloud(cols, RADAR_FIELDS)


def synthetic_sample(spec: RunSpec, seed: int = 0) -> tuple[dict[str, SensorData], str]:
    """{dataset sensor: synthetic data} for every sensor the recipe reads, and its summary."""
    from mpr.model import build_representations

    sizes = SENSOR_SIZES.get(_dataset_name(spec), SENSOR_SIZES["mulran"])
    rng = np.random.default_rng(seed)
    sample: dict[str, SensorData] = {}
    for sensor, rep in build_representations(spec).items():
        source = spec.source_of(sensor)
        if source in sample:
            continue
        kind, size = sizes.get(source, ("points", 64 * 1024))
        data = sensor_data(kind, size, rng)
        if not isinstance(data, tuple(rep.accepts)):  # e.g. a radar given as points
            kind = "points" if PointCloud in rep.accepts else "polar_scan"
            size = 64 * 1024 if kind == "points" else SYNTHETIC_SCAN[0]
            data = sensor_data(kind, size, rng)
        sample[source] = data
    summary = ", ".join(
        f"{s}: {type(d).__name__} {len(d.points) if isinstance(d, PointCloud) else len(d.azimuths)}"
        for s, d in sample.items()
    )
    return sample, summary


def _descriptors(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    x = rng.random((n, dim), dtype=np.float32)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def _cycle(calls: Sequence[Callable[[], Any]]) -> Callable[[], Any]:
    """One callable that runs the next of ``calls`` each time."""
    it: Iterator[Callable[[], Any]] = iter(())

    def run() -> Any:
        nonlocal it
        try:
            fn = next(it)
        except StopIteration:
            it = iter(calls)
            fn = next(it)
        return fn()

    return run


def measure(
    name: str,
    registries: Registries,
    database: int = 10000,
    queries: int = 50,
    iters: int = 20,
    warmup: int = 3,
    threads: int = 1,
    seed: int = 0,
) -> RuntimeRow:
    """The runtime row of one recipe (see the module docstring)."""
    from mpr.api import load
    from mpr.summary import summarize
    from mpr.validate import load_spec

    for what, value, least in (
        ("database", database, 1),
        ("queries", queries, 1),
        ("iters", iters, 1),
        ("warmup", warmup, 0),
        ("threads", threads, 1),
    ):
        if value < least:
            raise MprError(f"methods_runtime: --{what} must be at least {least}, got {value}")
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        spec = load_spec(name, ["device=cpu", "tracking.enabled=false"], registries)
        model = load(spec, device="cpu", precision="fp32", registries=registries)
        sample, sensors = synthetic_sample(spec, seed)
        images = model.render(sample)
        nothing = lambda: None  # noqa: E731 (no device to synchronise)
        times = time_calls(
            {
                "render": lambda: model.render(sample),
                "network": lambda: model.describe_images(images),
                "extract": lambda: model.describe(sample),
            },
            warmup,
            iters,
            nothing,
        )
        summary = summarize(spec)
        config = chosen_retriever(spec.eval)
        settings = spec.eval
        k = min(database, max([*settings.recall_at, settings.top_k_saved, 1]))
        rng = np.random.default_rng(seed)
        dim = model.descriptor_dim
        db = PlaceDatabase(dim=dim, retriever=config, registries=spec.registries)
        db.add(_descriptors(database, dim, rng))
        qs = _descriptors(queries, dim, rng)
        search = _cycle([lambda q=q: db.query(q, k=k) for q in qs])
        query = time_calls({"query": search}, min(2, queries), queries, nothing)["query"]
        batch = time_calls({"batch": lambda: db.query_batch(qs, k=k)}, 1, 3, nothing)["batch"]
        params = int(summary.parameters)
        return RuntimeRow(
            recipe=name,
            sensors=sensors,
            descriptor_dim=int(dim),
            retriever=str(config["name"]),
            parameters=params,
            macs=int(summary.macs),
            gflops=2 * summary.macs / 1e9 if params else None,
            render_ms=times["render"].median,
            network_ms=times["network"].median,
            extract_ms=times["extract"].median,
            query_ms=query.median,
            batch_query_ms=batch.median / queries,
            database=database,
            queries=queries,
            k=k,
            threads=torch.get_num_threads(),
        )
    finally:
        torch.set_num_threads(before)


def runtime_table(
    names: Sequence[str] | None = None,
    registries: Registries | None = None,
    progress: Callable[[str], None] | None = None,
    **kw: Any,
) -> list[RuntimeRow]:
    """:func:`measure` of every recipe of ``names`` (default :func:`method_recipes`)."""
    from mpr.plugins import get_registries

    reg = registries or get_registries()
    rows = []
    for name in names or method_recipes():
        if progress is not None:
            progress(name)
        rows.append(measure(name, reg, **kw))
    return rows


def _cell(key: str, row: RuntimeRow) -> str:
    value = getattr(row, key)
    if key == "gflops":
        return "n/a" if value is None else f"{value:.3g}"
    if key == "parameters":
        return f"{value:,}"
    if key.endswith("_ms"):
        return f"{value:.0f}" if value >= 1000 else f"{value:.3g}"
    return str(value)


def markdown(rows: Sequence[RuntimeRow], header: str = "") -> str:
    """The rows as a Markdown table (after ``header``, if any)."""
    lines = [header.rstrip() + "\n"] if header else []
    lines.append("| " + " | ".join(title for _, title in COLUMNS) + " |")
    lines.append("|" + "|".join("---" for _ in COLUMNS) + "|")
    for row in rows:
        lines.append("| " + " | ".join(_cell(key, row) for key, _ in COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def header(argv: Sequence[str], args: argparse.Namespace, load: tuple[float, ...]) -> str:
    """How the table was measured: the command, the machine and its load average."""
    command = "python benchmarks/methods_runtime.py"
    if argv:
        command += " " + " ".join(argv)
    cpu = cpu_model()
    return "\n".join(
        [
            "# Method runtimes",
            "",
            f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} with",
            "",
            "```",
            command,
            "```",
            "",
            f"CPU: {cpu}, {os.cpu_count()} cores, torch {torch.__version__}, {args.threads} torch "
            f"thread(s), fp32; load average before the run {load[0]:.2f} / {load[1]:.2f} / "
            f"{load[2]:.2f} (1 / 5 / 15 min; above 0 means other work shared the cores, and "
            "the times are then upper bounds for an idle machine).",
            "",
            f"Extraction: median of {args.iters} runs after {args.warmup} warm-up runs, batch 1, "
            "one synthetic raw frame of the dataset's sensor sizes (render = the "
            "representations, network = the untrained model on the rendered images, extract = "
            "both through `PlaceModel.describe`). Retrieval: `PlaceDatabase.query` of one "
            f"descriptor against {args.database} synthetic descriptors with the retriever `mpr "
            f"eval` uses, k as `mpr eval` asks for, median of {args.queries} queries one at a "
            f"time; batched: the {args.queries} queries in one `query_batch` call (median of "
            "3), per query. GFLOPs: 2 x the multiply-accumulates of `mpr model bench` / `mpr "
            "model summary` per frame, the network only (n/a: no network parameters; rendering "
            "and search are not counted). The synthetic frames: the module docstring of "
            "`benchmarks/methods_runtime.py`.",
            "",
        ]
    )


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recipes", nargs="*", help="Recipes (default: methods/* and quickstart).")
    parser.add_argument("--database", type=int, default=10000, help="Database descriptors.")
    parser.add_argument("--queries", type=int, default=50, help="Timed retrieval queries.")
    parser.add_argument("--iters", type=int, default=20, help="Timed extraction runs.")
    parser.add_argument("--warmup", type=int, default=3, help="Extraction warm-up runs.")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads.")
    parser.add_argument("--json", action="store_true", help="Print the rows as JSON.")
    parser.add_argument("--out", type=Path, help="Also write the Markdown table here.")
    args = parser.parse_args(argv)
    load = os.getloadavg()
    try:
        rows = runtime_table(
            args.recipes or None,
            progress=lambda n: print(f"measuring {n}", file=sys.stderr, flush=True),
            database=args.database,
            queries=args.queries,
            iters=args.iters,
            warmup=args.warmup,
            threads=args.threads,
        )
    except MprError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = markdown(rows, header(argv, args, load))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    if args.json:
        print(json.dumps([r.as_dict() for r in rows], indent=1))
    else:
        print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
