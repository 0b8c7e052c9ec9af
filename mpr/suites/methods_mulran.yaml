# The methods comparison with scanning radar, in the layout of the paper's tables: trained on
# MulRan Sejong, tested on MulRan Sejong, Riverside and DCC, and (never trained on, as in the
# paper) Oxford Radar RobotCar in rain and Boreas in snow and rain; AR@1 / AR@5 / AR@10 /
# max F1 per split, with a modality column, on clear queries and under simulated fog
# (Sejong-Fog is the paper's fog split). Needs ./data/mulran, ./data/oxford-radar-robotcar
# and ./data/boreas (docs/datasets.md).
#
# Every row reads the same `data` block (the suite's `set`), so every method is trained and
# tested on the same splits. LRFusionPR-L and -R are the MulRan recipe with one modality
# removed. To leave a dataset out, copy this file and delete its test splits.
name: methods-mulran
description: methods on MulRan / Oxford Radar / Boreas (scanning radar) x 3 seeds
recipes:
  - {recipe: mulran/sejong, label: lrfusionpr, row: LRFusionPR}
  - recipe: mulran/sejong
    label: lrfusionpr_l
    row: LRFusionPR-L
    set:
      sensors.radar: !delete
      branches.fusion: !delete
      branches.radar: !delete
      branches.lidar: {inputs: [lidar], aggregator: {name: netvlad}}
      descriptor: [lidar]
      losses: [{name: lazy_triplet, weight: 1.0, margin: 0.5}]
  - recipe: mulran/sejong
    label: lrfusionpr_r
    row: LRFusionPR-R
    set:
      sensors.lidar: !delete
      branches.fusion: !delete
      descriptor: [radar]
      losses: [{name: lazy_triplet, weight: 1.0, margin: 0.5}]
  - {recipe: methods/scan_context, label: scan_context, row: Scan Context}
  - {recipe: methods/radar_scan_context, label: radar_scan_context, row: Radar Scan Context}
  - {recipe: methods/raplace, label: raplace, row: RaPlace}
  - {recipe: methods/radvlad, label: radvlad, row: RadVLAD}
  - {recipe: methods/fft_radvlad, label: fft_radvlad, row: FFT-RadVLAD}
  - {recipe: methods/bevplace, label: bevplace, row: BEVPlace++}
  - {recipe: methods/late_fusion, label: late_fusion, row: late fusion}
seeds: [0, 1, 2]
set:
  data:
    cache: data/mulran/.mpr-cache
    train: {name: mulran, root: data/mulran, split: sejong, part: train, on_error: skip}
    test:
      Sejong: {name: mulran, root: data/mulran, split: sejong, on_error: skip}
      Riverside: {name: mulran, root: data/mulran, split: riverside, on_error: skip}
      DCC: {name: mulran, root: data/mulran, split: dcc, on_error: skip}
      Oxford-Rain: {name: oxford, root: data/oxford-radar-robotcar, split: rain}
      Bor-Snow: {name: boreas, root: data/boreas, split: snow}
      Bor-Rain: {name: boreas, root: data/boreas, split: rain}
  train.augment.weather: []
conditions:
  - clear
  - fog: [200, 100, 50]   # visibility in metres (the weather plugin's fog model)
tables: [methods, modality, fog]
