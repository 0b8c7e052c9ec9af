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
# About 3.5 times the quickstart's training tuples per epoch: 3 epochs are about 1.3 times
# its tuples.
train:
  epochs: 3
  scheduler: {step_size: 2, gamma: 0.5}
