"""Time the polar BEV projection of a synthetic 64-beam LiDAR scan on one CPU thread.

Usage: ``.venv/bin/python benchmarks/polar_bev_projection.py [--runs 300] [--batch 64]``

The scan is ray-cast in a street-like scene (ground plane plus walls of random distance and
height per azimuth sector): 64 beams from +2 to -24.9 deg, 2048 azimuths = 131 072 points,
intensity as a fourth column. Reported: the median time of one projection (several
configurations) and the throughput of rendering a batch of distinct scans one after another.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

import mpr  # noqa: E402
from mpr.frames import PointCloud, PolarScan  # noqa: E402

SENSOR_HEIGHT = 1.73


def synthetic_scan(seed: int, beams: int = 64, azimuths: int = 2048) -> PointCloud:
    """A ray-cast 64-beam scan (beams x azimuths points) of a random street scene."""
    rng = np.random.default_rng(seed)
    elevation = np.deg2rad(np.linspace(2.0, -24.9, beams))[:, None]
    azimuth = np.linspace(-math.pi, math.pi, azimuths, endpoint=False)[None, :]
    sectors = 64
    sector = ((azimuth + math.pi) / (2 * math.pi) * sectors).astype(int) % sectors
    wall_range = rng.uniform(6.0, 70.0, sectors)[sector]
    wall_height = rng.uniform(2.0, 20.0, sectors)[sector]
    tan_el = np.tan(elevation)
    with np.errstate(divide="ignore"):
        ground_range = np.where(tan_el < 0, SENSOR_HEIGHT / -tan_el, np.inf)
    wall_z = tan_el * wall_range  # relative to the sensor
    hits_wall = (wall_range < ground_range) & (wall_z < wall_height - SENSOR_HEIGHT)
    horizontal = np.where(hits_wall, wall_range, np.minimum(ground_range, 150.0))
    horizontal = horizontal * rng.normal(1.0, 0.002, horizontal.shape)
    x = horizontal * np.cos(azimuth)
    y = horizontal * np.sin(azimuth)
    z = horizontal * tan_el
    intensity = rng.uniform(0, 255, x.shape)
    pts = np.stack([a.ravel() for a in (x, y, z, intensity)], axis=1).astype(np.float32)
    return PointCloud(pts, ("x", "y", "z", "intensity"))


def median_ms(fn: Callable[[], object], runs: int) -> float:
    fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=300, help="timed runs per configuration")
    parser.add_argument("--batch", type=int, default=64, help="scans in the throughput batch")
    args = parser.parse_args()
    torch.set_num_threads(1)
    reps = mpr.get_registries().representations
    scan = synthetic_scan(0)
    configs = {
        "polar_bev 200x900 (defaults)": {"name": "polar_bev"},
        "polar_bev 200x900, z > -1 m": {"name": "polar_bev", "z_min": -1.0},
        "polar_bev 200x900, z > -1 m, voxel 0.4 m (reference LiDAR)": {
            "name": "polar_bev", "z_min": -1.0, "voxel_size": 0.4},
        "cartesian_bev 200x200": {"name": "cartesian_bev"},
    }
    print(f"scan: {len(scan)} points, numpy {np.__version__}, torch threads "
          f"{torch.get_num_threads()}, median of {args.runs} runs")
    for label, config in configs.items():
        rep = reps.build(config)
        print(f"  {label:<62} {median_ms(lambda r=rep: r.render(scan), args.runs):7.3f} ms")

    radar = reps.build({"name": "polar_bev", "rows": 50, "cols": 225})
    rng = np.random.default_rng(1)
    polar = PolarScan(rng.integers(0, 256, (400, 3360)).astype(np.uint8), 0.0595,
                      np.arange(400) * (2 * math.pi / 400))
    radar_ms = median_ms(lambda: radar.render(polar), max(args.runs // 5, 10))
    print(f"  {'polar scan 400x3360 -> 50x225 (area average)':<62} {radar_ms:7.3f} ms")

    batch = [synthetic_scan(seed) for seed in range(args.batch)]
    for label, config in list(configs.items())[:1] + list(configs.items())[2:3]:
        rep = reps.build(config)
        start = time.perf_counter()
        for cloud in batch:
            rep.render(cloud)
        rate = len(batch) / (time.perf_counter() - start)
        print(f"throughput, {label}: {rate:.0f} scans/s ({len(batch)} scans)")


if __name__ == "__main__":
    main()
