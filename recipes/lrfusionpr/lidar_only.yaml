# Ablation LRFusionPR-L: the LiDAR encoder and one NetVLAD, no radar.
# Standalone rather than `extends: base.yaml`: an extending recipe cannot drop the inherited
# radar sensor and branches. Train settings are the mpr defaults (= base.yaml's).
name: lrfusionpr-lidar-only
seed: 0
sensors:
  lidar:
    representation: {name: polar_bev, rows: 200, cols: 900, max_range: 80.0}
    encoder: {name: resnet, depth: 18, stages: 4, positional_embedding: true}
branches:
  lidar:
    inputs: [lidar]
    aggregator: {name: netvlad}          # 64 clusters -> 256
descriptor: [lidar]
losses:
  - {name: lazy_triplet, weight: 1.0, margin: 0.5}
