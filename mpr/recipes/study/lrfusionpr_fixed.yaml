# The study town's LRFusionPR with the fusion half weighted 0.25 for every query (a sixteenth
# of its share of every squared distance): `study/lrfusionpr` without its query gate, searched
# as a gated query is. Training ignores branch weights and gates, so `mpr study study`
# evaluates it from the same trainings.
extends: study/lrfusionpr
name: study-lrfusionpr-fixed
branches:
  fusion:
    weight: 0.25
    gate: !delete
