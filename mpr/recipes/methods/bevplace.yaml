# BEVPlace++ (Luo et al., T-RO 2025), LiDAR part, on the quickstart town: a Cartesian density
# BEV over 80 m (the range the LRFusionPR paper extended it to), a rotation-equivariant encoder
# around a ResNet trunk (exact under quarter turns) and NetVLAD. 64 x 64 cells of 2.5 m: with
# cells of 1.24 m (129 x 129) the loss stayed at the margin through the first epoch on the
# study town (docs/methods/bevplace.md).
extends: quickstart/fusion
name: bevplace
sensors:
  radar: !delete
  lidar:
    representation: {name: cartesian_bev, rows: 64, cols: 64, max_range: 80.0, z_min: -1.5}
    encoder: {name: rotation_equivariant, backbone: resnet, depth: 18, stages: 3, width: 16}
branches:
  fusion: !delete
  radar: !delete
  lidar:
    inputs: [lidar]
    aggregator: {name: netvlad, clusters: 16, dim: 128}
descriptor: [lidar]
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
