# The study town's LRFusionPR searched with both halves of the descriptor at weight 1 and no
# query gate, the paper's descriptor. Training ignores branch weights and gates, so
# `mpr study study` evaluates this from the `study/lrfusionpr` trainings.
extends: study/lrfusionpr
name: study-lrfusionpr-equal
branches:
  fusion:
    weight: !delete  # the default, 1
    gate: !delete
