# Ablation LRFusionPR-R: the radar encoder and one NetVLAD, no LiDAR (and no distillation).
# Standalone rather than `extends: base.yaml`: an extending recipe cannot drop the inherited
# LiDAR sensor and fusion branch. Train settings are the mpr defaults (= base.yaml's).
name: lrfusionpr-radar-only
seed: 0
sensors:
  radar:
    representation: {name: polar_bev, rows: 50, cols: 225, max_range: 80.0}
    encoder: {name: resnet, depth: 18, stages: 2, stem_relu: false, positional_embedding: true}
branches:
  radar:
    inputs: [radar]
    aggregator: {name: netvlad, clusters: 32}
descriptor: [radar]
losses:
  - {name: lazy_triplet, weight: 1.0, margin: 0.5}
