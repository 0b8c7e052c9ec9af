# `study/radar_only` searched with its database also described turned by a quarter, a half and
# three quarters of the encoders' stride (16 of the LiDAR's 256 columns, 8 of the radar's 128:
# 22.5 degrees); each database frame counts at its nearest copy. Training ignores evaluation
# settings, so `mpr study study` evaluates this from the same trainings as `study/radar_only`
# (README, "Rotation"; docs/evaluation.md).
extends: study/radar_only
name: study-radar-only-db-turns
eval:
  database_rotations: [5.625, 11.25, 16.875]
