"""Points per LiDAR scan, radar detections per sweep and generation time of simworld presets.

    .venv/bin/python benchmarks/simworld_stats.py [--preset quickstart] [--frames 40]

Renders ``--frames`` keyframes per format in this process (one core) and prints a table.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from mpr_simworld.presets import get_preset
from mpr_simworld.sessions import Renderer, build_sessions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quickstart")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=40)
    args = ap.parse_args()
    preset = get_preset(args.preset)
    _, sessions = build_sessions(preset, args.seed)
    jobs = [(s.index, j) for s in sessions for j in range(len(s.keyframes))]
    pick = [jobs[i] for i in np.linspace(0, len(jobs) - 1, args.frames).astype(int)]
    rows = []
    for fmt in ("mulran", "nuscenes"):
        renderer = Renderer(preset, args.seed, fmt, sessions)
        times, lidar, radar, kept = [], [], [], []
        for si, j in pick:
            t0 = time.perf_counter()
            out = renderer.mulran(si, j) if fmt == "mulran" else renderer.nuscenes(si, j)
            times.append(time.perf_counter() - t0)
            if fmt == "mulran":
                lidar.append(int((~(out["ouster"] == 0).all(1)).sum()))
            else:
                lidar.append(len(out["lidar"]))
                for sweeps in out["radar"].values():
                    for _, _, rec in sweeps:
                        radar.append(len(rec))
                        ok = (rec["invalid_state"] == 0) & (rec["dyn_prop"] <= 6) & (
                            rec["ambig_state"] == 3
                        )
                        kept.append(int(ok.sum()))
        rows.append((fmt, np.mean(lidar), np.mean(radar) if radar else None,
                     np.mean(kept) if kept else None, 1000 * np.mean(times)))  # fmt: skip
    total = sum(len(s.keyframes) for s in sessions)
    print(f"simworld preset '{args.preset}', seed {args.seed}: {total} keyframes, "
          f"{args.frames} rendered per format")  # fmt: skip
    print(f"{'format':<10}{'LiDAR pts/scan':>16}{'radar det/sweep':>17}{'after filters':>15}"
          f"{'ms/keyframe':>13}")  # fmt: skip
    for fmt, lid, rad, kep, ms in rows:
        r = f"{rad:.1f}" if rad is not None else "-"
        k = f"{kep:.1f}" if kep is not None else "-"
        print(f"{fmt:<10}{lid:>16.0f}{r:>17}{k:>15}{ms:>13.1f}")


if __name__ == "__main__":
    main()
