# The methods comparison on nuScenes with single-chip radar, in the layout of the paper's
# tables: trained on Boston Seaport (BS), tested on BS, Singapore OneNorth (SON) and Singapore
# Queenstown (SQ); AR@1 / AR@5 / AR@10 / max F1 per split, with a modality column, on clear
# queries and under simulated fog (SQ-Fog is the paper's fog split). Needs the nuScenes
# v1.0-trainval and v1.0-test files in ./data/nuscenes (docs/datasets.md).
#
# Every row reads the same `data` block (the suite's `set`), so every method is trained and
# tested on the same splits. LRFusionPR-L and -R are the nuScenes recipe with one modality
# removed. Methods that need a scanning radar's polar image (Radar Scan Context, RaPlace,
# RadVLAD, FFT-RadVLAD) are in methods_mulran.
name: methods-nuscenes
description: methods on nuScenes BS / SON / SQ (single-chip radar) x 3 seeds
recipes:
  - {recipe: nuscenes/boston_seaport, label: lrfusionpr, row: LRFusionPR}
  - recipe: nuscenes/boston_seaport
    label: lrfusionpr_l
    row: LRFusionPR-L
    set:
      sensors.radar: !delete
      branches.fusion: !delete
      branches.radar: !delete
      branches.lidar: {inputs: [lidar], aggregator: {name: netvlad}}
      descriptor: [lidar]
      losses: [{name: lazy_triplet, weight: 1.0, margin: 0.5}]
  - recipe: nuscenes/boston_seaport
    label: lrfusionpr_r
    row: LRFusionPR-R
    set:
      sensors.lidar: !delete
      branches.fusion: !delete
      descriptor: [radar]
      losses: [{name: lazy_triplet, weight: 1.0, margin: 0.5}]
  - {recipe: methods/autoplace_nuscenes, label: autoplace, row: AutoPlace}
  - {recipe: methods/autoplace_rcs, label: autoplace_rcs, row: AutoPlace + RCS re-ranking}
  - {recipe: methods/scan_context, label: scan_context, row: Scan Context}
  - {recipe: methods/bevplace, label: bevplace, row: BEVPlace++}
  - {recipe: methods/late_fusion, label: late_fusion, row: late fusion}
seeds: [0, 1, 2]
set:
  data:
    cache: data/nuscenes/.mpr-cache
    train: {name: nuscenes, root: data/nuscenes, split: boston-seaport}
    test:
      BS: {name: nuscenes, root: data/nuscenes, split: boston-seaport}
      SON: {name: nuscenes, root: data/nuscenes, split: singapore-onenorth}
      SQ: {name: nuscenes, root: data/nuscenes, split: singapore-queenstown}
  train.augment.weather: []
conditions:
  - clear
  - fog: [200, 100, 50]   # visibility in metres (the weather plugin's fog model)
tables: [methods, modality, fog]
