# `study/distillation` (LRFusionPR without the structure-aware loss) searched with both halves
# of the descriptor at weight 1, the paper's descriptor; evaluated from the
# `study/distillation` trainings.
extends: study/distillation
name: study-distillation-equal
branches:
  fusion:
    weight: !delete  # the default, 1
    gate: !delete
