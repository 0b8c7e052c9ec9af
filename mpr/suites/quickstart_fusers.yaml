# Polar cross-attention against concatenation in the quickstart fusion model: the concat
# recipe with the quickstart study's seeds and conditions (its cross-attention rows are the
# quickstart study's fusion rows). `mpr study quickstart_fusers`.
name: study-quickstart-fusers
description: quickstart fusion with concat fusion x 3 seeds x weather and rotation conditions
synthesize: {preset: quickstart, seed: 0}
recipes:
  - {recipe: quickstart/fusion_concat, label: fusion_concat, row: LiDAR + radar by concat}
seeds: [0, 1, 2]
conditions:
  - clear
  - fog: [200, 100, 50, 30]
  - rain
  - snow
  - rotate: [0, 60, 120, 180, 240, 300]
tables: [ablation, fog, rotation]
