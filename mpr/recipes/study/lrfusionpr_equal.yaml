# The study town's LRFusionPR searched with both halves of the descriptor at weight 1, the
# paper's descriptor. Training ignores branch weights, so `mpr study study` evaluates this from
# the `study/lrfusionpr` trainings.
extends: study/lrfusionpr
name: study-lrfusionpr-equal
branches:
  fusion:
    weight: !delete  # the default, 1
