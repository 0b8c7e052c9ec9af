# Study ablation row "+ distillation branch": LRFusionPR without the structure-aware loss. The
# radar branch is trained by its own triplet term only.
extends: study/lrfusionpr
name: study-distillation
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
  - {name: triplet, weight: 1.0, margin: 0.5, on: radar}
