# Study ablation row "+ polar cross-attention": LiDAR and radar fused by polar cross-attention,
# no radar distillation branch (the descriptor is the fusion branch's alone).
extends: study/lrfusionpr
name: study-cross-attention
branches:
  radar: !delete
  # the descriptor is this branch alone: LRFusionPR's retrieval weight and gate on it would
  # only scale its distances
  fusion:
    weight: !delete
    gate: !delete
descriptor: [fusion]
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
