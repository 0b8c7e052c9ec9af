# BEVPlace++ (Luo et al., T-RO 2025), LiDAR part, on the quickstart town: a Cartesian density
# BEV over 80 m (the range the LRFusionPR paper extended it to), a rotation-equivariant encoder
# (exact under quarter turns) and NetVLAD.
extends: quickstart/fusion
name: bevplace
sensors:
  radar: !delete
  lidar:
    representation: {name: cartesian_bev, rows: 128, cols: 128, max_range: 80.0, z_min: -1.5}
    encoder: {name: rotation_equivariant, channels: [16, 32, 64, 64], pools: 3}
branches:
  fusion: !delete
  radar: !delete
  lidar:
    inputs: [lidar]
    aggregator: {name: netvlad, clusters: 16, dim: 128}
descriptor: [lidar]
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
