# Study ablation row "+ radar by concatenation": LiDAR and radar features concatenated and
# convolved (no polar cross-attention), no radar distillation branch.
extends: study/cross_attention
name: study-concat
branches:
  fusion:
    fuser: {name: concat, kernel_size: 3, azimuth_padding: circular}
