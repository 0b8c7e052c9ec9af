# The study town's LRFusionPR: the quickstart model (LiDAR + scanning radar, polar
# cross-attention, NetVLAD, radar distillation branch with the structure-aware loss) trained
# on the town written by `mpr data synth data/study --preset study --format mulran`: a 2.5 km
# route through 6 x 4 blocks at the real sensors' densities (Ouster 64 x 1024, Navtech 3360
# range bins). The full architecture row of the study suite (`mpr study study`); the other rows
# extend this recipe and remove one component each.
extends: quickstart/fusion
name: study-lrfusionpr
# every module draws its initial weights from its own generator (seed and module name): each
# ablation row starts its encoders, fusers and aggregators where this recipe starts them with
# the same seed, so rows differ by what they add or leave out, not by their initial draws.
# Measured on seed 0 (docs/training.md): the radar branch's initial weights alone move a
# radar-only model's AR@1 from 84.94 to 75.65.
init: per_module
data:
  cache: data/study/.mpr-cache
  train:
    # the last 15 % of Sim02 are validation queries (validation AR@1 per epoch, best.pt)
    {name: mulran, root: data/study, split: generic, part: train, test_centres: [],
     database_sequences: [Sim01], query_sequences: [Sim02], val_fraction: 0.15}
  test:
    # Sim03: two days later, in both lanes, part of the route driven backwards (Sim04, a day
    # after that, is another test session: add it to query_sequences or as a second split)
    town:
      {name: mulran, root: data/study, split: generic, part: test, test_centres: [],
       database_sequences: [Sim01], query_sequences: [Sim03]}
# The structure-aware loss decays over the run as the reference decays it on MulRan (factor
# 1 / (1 + exp(10 (e / 3 - 0.5))) at epoch e: 0.84, 0.16, 0.01). Held at weight 5 for the three
# epochs it pulled the radar branch 3 to 4 points below a radar-only model (radar half alone:
# 77.76 / 78.12 on seeds 0 / 1 against 80.59 / 80.82 decayed; docs/training.md).
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
  - {name: triplet, weight: 1.0, margin: 0.5, on: radar}
  - {name: structure_aware, weight: 5.0, teacher: fusion, student: radar, beta: 0.0002,
     decay: sigmoid, decay_epochs: 3}
# The fusion half of the descriptor weighted 0.5 at retrieval (a quarter of its share of every
# squared distance), and 0.125 for a query whose LiDAR looks degraded: the gate compares the
# query's LiDAR range profile with the database's and lowers the weight (x 0.25) below the
# database frames' own 1st percentile. In dense fog and snow the fusion half is mostly LiDAR
# noise: there the radar half decides, as with a fixed weight of 0.25, and in clear weather
# the fusion half keeps the share of a weight of 0.5 (docs/evaluation.md, "Query gates").
# Training ignores both (one training serves every weight); `study/lrfusionpr_equal` is the
# paper's descriptor, both halves at weight 1.
branches:
  fusion:
    weight: 0.5
    gate: {sensor: lidar, low: 0.25, percentile: 1}
# About 3.5 times the quickstart's training tuples per epoch: 3 epochs are about 1.3 times
# its tuples.
train:
  epochs: 3
  scheduler: {step_size: 2, gamma: 0.5}
