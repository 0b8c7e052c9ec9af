# Study ablation row "LiDAR only": the study model's LiDAR encoder and NetVLAD, no radar.
extends: study/lrfusionpr
name: study-lidar-only
sensors:
  radar: !delete
branches:
  fusion: !delete
  radar: !delete
  lidar:
    inputs: [lidar]
    aggregator: {name: netvlad, clusters: 16, dim: 128}
descriptor: [lidar]
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
