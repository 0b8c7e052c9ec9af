# Study input-modality row "radar only": the study model's radar encoder and NetVLAD, no LiDAR.
extends: study/lrfusionpr
name: study-radar-only
sensors:
  lidar: !delete
branches:
  fusion: !delete
descriptor: [radar]
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
train:
  augment: {weather: []}  # fog changes only the LiDAR, which this model does not see
