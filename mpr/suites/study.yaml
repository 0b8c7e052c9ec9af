# The study: the paper's architecture ablation and input-modality tables on the study town
# (`--preset study`: 6 x 4 blocks, 2.5 km route, real sensor densities), 3 seeds, under clear
# queries, a fog visibility sweep, rain, snow and query rotations. Each architecture is also
# evaluated untrained (random weights from the seed): a trained model that is not far above
# its untrained self has collapsed. `mpr study study` synthesizes the town in ./data/study
# when it is missing.
name: study
description: architecture ablation and input modalities on the study town x 3 seeds
synthesize: {preset: study, seed: 0}
recipes:
  - {recipe: study/lidar_only, label: lidar_only, row: LiDAR only}
  - {recipe: study/radar_only, label: radar_only, row: radar only}
  - {recipe: study/concat, label: concat, row: + radar (concatenation)}
  - {recipe: study/cross_attention, label: cross_attention, row: + polar cross-attention}
  - {recipe: study/distillation, label: distillation, row: + distillation branch}
  - {recipe: study/lrfusionpr, label: lrfusionpr, row: + structure-aware loss (LRFusionPR)}
  # the same trainings as the two rows above (branch weights and gates are not trained
  # with), searched with both halves at weight 1 (the paper's descriptor), and with the fusion
  # half x 0.5 and x 0.25 for every query (the two ends of LRFusionPR's query gate)
  - {recipe: study/distillation_equal, label: distillation_equal,
     row: + distillation branch with the halves equal}
  - {recipe: study/lrfusionpr_equal, label: lrfusionpr_equal,
     row: LRFusionPR with the halves equal (the paper's descriptor)}
  - {recipe: study/lrfusionpr_weighted, label: lrfusionpr_weighted,
     row: LRFusionPR with the fusion half x 0.5}
  - {recipe: study/lrfusionpr_fixed, label: lrfusionpr_fixed,
     row: LRFusionPR with the fusion half x 0.25}
  # the same trainings again, the database also described at three sub-stride turns
  - {recipe: study/lidar_only_db_turns, label: lidar_only_db_turns,
     row: LiDAR only + database turns}
  - {recipe: study/radar_only_db_turns, label: radar_only_db_turns,
     row: radar only + database turns}
  - {recipe: study/lrfusionpr_db_turns, label: lrfusionpr_db_turns,
     row: LRFusionPR + database turns}
  - {recipe: study/lrfusionpr_weighted_db_turns, label: lrfusionpr_weighted_db_turns,
     row: LRFusionPR x 0.5 + database turns}
  - {recipe: study/lidar_only, label: lidar_only_untrained, row: LiDAR only untrained,
     untrained: true}
  - {recipe: study/radar_only, label: radar_only_untrained, row: radar only untrained,
     untrained: true}
  - {recipe: study/lrfusionpr, label: lrfusionpr_untrained, row: LRFusionPR untrained,
     untrained: true}
seeds: [0, 1, 2]
conditions:
  - clear
  - fog: [200, 100, 50, 30]   # visibility in metres (the weather plugin's fog model)
  - rain                      # 10 mm/h
  - snow                      # 1 mm/h of melted water
  - rotate: [0, 60, 120, 180, 240, 300]
tables: [ablation, modality, fog, rotation]
