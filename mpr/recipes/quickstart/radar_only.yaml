# The quickstart's radar-only variant: the same radar encoder and NetVLAD, no LiDAR.
extends: quickstart/fusion
name: quickstart-radar-only
sensors:
  lidar: !delete
branches:
  fusion: !delete
descriptor: [radar]
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
train:
  augment: {weather: []}  # fog changes only the LiDAR, which this model does not see
