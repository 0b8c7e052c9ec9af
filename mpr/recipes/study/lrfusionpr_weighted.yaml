# The study town's LRFusionPR with the fusion half of the descriptor weighted 0.5 at retrieval
# for every query (a quarter of its share of every squared distance): `study/lrfusionpr`
# without its query gate, the gate's clear-weather end. Training ignores branch weights and
# gates, so `mpr study study` evaluates it from the same trainings. In dense fog and snow the
# fusion half is mostly LiDAR noise (docs/training.md, "Weather: which half of the descriptor
# fails").
extends: study/lrfusionpr
name: study-lrfusionpr-weighted
branches:
  fusion:
    weight: 0.5
    gate: !delete
