# The fusion branch's NetVLAD swapped for GeM pooling projected to the same 256 dimensions.
# (The radar branch keeps its NetVLAD: an extending recipe cannot drop the inherited
# `clusters: 32`, which GeM does not have.)
extends: base.yaml
name: lrfusionpr-gem
branches:
  fusion:
    aggregator: {name: gem, dim: 256}
