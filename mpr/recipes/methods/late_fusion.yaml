# Late fusion (MinkLoc++-style) on the quickstart town: a LiDAR branch and a radar branch, each
# its own encoder and NetVLAD, trained jointly; the descriptor concatenates the two.
extends: quickstart/fusion
name: late-fusion
branches:
  fusion: !delete
  lidar:
    inputs: [lidar]
    aggregator: {name: netvlad, clusters: 16, dim: 128}
  radar:
    inputs: [radar]
    aggregator: {name: netvlad, clusters: 8, dim: 128}
descriptor: [lidar, radar]
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
