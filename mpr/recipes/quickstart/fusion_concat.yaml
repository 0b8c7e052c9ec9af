# The quickstart fusion model with channel concatenation instead of polar cross-attention:
# the paper's "radar input without polar cross-attention" ablation row.
extends: quickstart/fusion
name: quickstart-fusion-concat
branches:
  fusion:
    fuser: {name: concat, kernel_size: 3, azimuth_padding: circular}
