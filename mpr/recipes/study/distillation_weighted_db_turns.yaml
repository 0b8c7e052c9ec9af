# `study/distillation_weighted` searched with its database also described turned by a quarter,
# a half and three quarters of the encoders' stride (16 of the LiDAR's 256 columns, 8 of the
# radar's 128: 22.5 degrees); each database frame counts at its nearest copy. Evaluated from
# the `study/distillation` trainings (README, "Rotation"; docs/evaluation.md).
extends: study/distillation_weighted
name: study-distillation-weighted-db-turns
eval:
  database_rotations: [5.625, 11.25, 16.875]
