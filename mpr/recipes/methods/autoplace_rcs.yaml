# AutoPlace with its RCS histogram re-ranking (Cai et al., ICRA 2022): the spatial model of
# methods/autoplace_nuscenes, plus a parameter-free branch holding the histogram of the static
# radar points' RCS (25 bins of 2 dBsm over -10..40 dBsm). Retrieval takes the 10 nearest
# spatial descriptors and re-orders them by 0.5 x squared L2 + 0.5 x KL divergence of the
# histograms. The triplet loss trains the spatial branch only.
extends: methods/autoplace_nuscenes
name: autoplace-rcs
sensors:
  rcs:
    source: radar
    representation: {name: rcs_histogram, bins: 25, rcs_min: -10.0, rcs_max: 40.0,
                     max_range: 80.0, max_radial_speed: 0.5}
    encoder: {name: identity}
branches:
  rcs:
    inputs: [rcs]
    aggregator: {name: flatten}
descriptor: [radar, rcs]
losses:
  - {name: lazy_triplet, weight: 1.0, margin: 0.5, on: radar}
eval:
  retriever: {name: autoplace_rcs, bins: 25, candidates: 10, alpha: 0.5}
