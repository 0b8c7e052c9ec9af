# The methods comparison on the quickstart town (`methods` is the same on the study town):
# the quickstart recipes and the baseline methods that run on it (mpr/recipes/methods, all
# but the nuScenes-only AutoPlace), 3 seeds, on clear queries, fog at 50 m visibility and
# queries rotated by 180 degrees. Non-learned methods (Scan Context, Radar Scan Context,
# RaPlace) are not trained: every seed evaluates the same model, so their spread comes from
# the weather's own draws only.
name: methods-quickstart
description: every method on the quickstart town x 3 seeds, clear / fog 50 m / rotated
synthesize: {preset: quickstart, seed: 0}
recipes:
  - {recipe: quickstart/fusion, label: lrfusionpr, row: LRFusionPR (quickstart)}
  - {recipe: quickstart/lidar_only, label: lidar_only, row: LRFusionPR LiDAR only}
  - {recipe: quickstart/radar_only, label: radar_only, row: LRFusionPR radar only}
  - {recipe: methods/scan_context, label: scan_context, row: Scan Context}
  - {recipe: methods/radar_scan_context, label: radar_scan_context, row: Radar Scan Context}
  - {recipe: methods/raplace, label: raplace, row: RaPlace}
  - {recipe: methods/radvlad, label: radvlad, row: RadVLAD}
  - {recipe: methods/fft_radvlad, label: fft_radvlad, row: FFT-RadVLAD}
  - {recipe: methods/bevplace, label: bevplace, row: BEVPlace++}
  - {recipe: methods/late_fusion, label: late_fusion, row: late fusion}
seeds: [0, 1, 2]
conditions:
  - clear
  - fog: [50]
  - rotate: [180]
tables: [methods]
