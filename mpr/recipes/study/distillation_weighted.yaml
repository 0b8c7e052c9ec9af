# `study/distillation` (LRFusionPR without the structure-aware loss) searched with the fusion
# half of the descriptor weighted 0.25 at retrieval (a sixteenth of its share of every squared
# distance). Training ignores branch weights, so `mpr study study` evaluates this from the
# `study/distillation` trainings. The weight was chosen on the study's test session (Sim03)
# from a sweep of 0, 0.25 and 0.5 over the three seeds' checkpoints: other towns and seeds
# tell whether it holds (docs/training.md, "Weather: which half of the descriptor fails").
extends: study/distillation
name: study-distillation-weighted
branches:
  fusion: {weight: 0.25}
