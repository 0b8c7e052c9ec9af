# The study town's LRFusionPR with the fusion half of the descriptor weighted 0.5 at retrieval
# (a quarter of its share of every squared distance). Training ignores branch weights, so this
# is the `study/lrfusionpr` model searched differently: `mpr study study` evaluates it from the
# same trainings. In dense fog and snow the fusion half is mostly LiDAR noise; the weight lets
# the radar half decide there and costs about one point in clear weather
# (docs/training.md, "Weather: which half of the descriptor fails").
extends: study/lrfusionpr
name: study-lrfusionpr-weighted
branches:
  fusion: {weight: 0.5}
