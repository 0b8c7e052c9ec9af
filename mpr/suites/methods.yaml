# The methods comparison on the study town (`--preset study`: real sensor densities, 2.5 k
# keyframes): the study's LRFusionPR recipes and every baseline method that runs on a scanning
# radar town (mpr/recipes/methods, all but the nuScenes-only AutoPlace), 3 seeds, on clear
# queries, fog at 50 and 30 m, snow and queries turned by 180 degrees. Every row reads the
# study's splits (Sim01 database, Sim02 training queries, Sim03 test queries) and trains as
# the study recipes do (3 epochs, lr halved after 2). Non-learned methods (Scan Context, Radar
# Scan Context, RaPlace) are not trained: every seed evaluates the same model, so their spread
# comes from the weather's own draws only. `methods_quickstart` is the same comparison on the
# quickstart town, in a few minutes per method.
name: methods
description: every method on the study town x 3 seeds, clear / fog 50, 30 m / snow / 180 deg
synthesize: {preset: study, seed: 0}
recipes:
  # the committed results were trained with the structure-aware loss held at weight 5 and
  # searched with equal halves, before the study recipe decayed it and weighted the fusion
  # half 0.25: these overrides keep them the suite's results
  - {recipe: study/lrfusionpr, label: lrfusionpr, row: LRFusionPR,
     set: {branches.fusion.weight: 1.0, losses: &held_losses [
       {name: triplet, weight: 1.0, margin: 0.5},
       {name: triplet, weight: 1.0, margin: 0.5, on: radar},
       {name: structure_aware, weight: 5.0, teacher: fusion, student: radar, beta: 0.0002}]}}
  # the same trainings, searched with the fusion half x 0.5 and the database turned
  - {recipe: study/lrfusionpr_weighted_db_turns, label: lrfusionpr_weighted_db_turns,
     row: LRFusionPR x 0.5 + database turns, set: {losses: *held_losses}}
  - {recipe: study/lidar_only, label: lidar_only, row: LRFusionPR LiDAR only}
  - {recipe: study/radar_only, label: radar_only, row: LRFusionPR radar only}
  - {recipe: methods/scan_context, label: scan_context, row: Scan Context}
  - {recipe: methods/radar_scan_context, label: radar_scan_context, row: Radar Scan Context}
  - {recipe: methods/raplace, label: raplace, row: RaPlace}
  - {recipe: methods/radvlad, label: radvlad, row: RadVLAD}
  - {recipe: methods/fft_radvlad, label: fft_radvlad, row: FFT-RadVLAD}
  - {recipe: methods/bevplace, label: bevplace, row: BEVPlace++}
  # evaluated as built: how far training takes it
  - {recipe: methods/bevplace, label: bevplace_untrained, row: BEVPlace++ untrained,
     untrained: true}
  - {recipe: methods/late_fusion, label: late_fusion, row: late fusion}
seeds: [0, 1, 2]
set:
  data.cache: data/study/.mpr-cache
  data.train:
    {name: mulran, root: data/study, split: generic, part: train, test_centres: [],
     database_sequences: [Sim01], query_sequences: [Sim02], val_fraction: 0.15}
  data.test:
    town:
      {name: mulran, root: data/study, split: generic, part: test, test_centres: [],
       database_sequences: [Sim01], query_sequences: [Sim03]}
  train.epochs: 3
  train.scheduler: {step_size: 2, gamma: 0.5}
  # the committed results (docs/results/methods/) were trained before the study recipes
  # moved to `init: per_module`; this keeps them the suite's results
  init: global
conditions:
  - clear
  - fog: [50, 30]   # visibility in metres (the weather plugin's fog model)
  - snow            # 1 mm/h of melted water
  - rotate: [180]
tables: [methods]
