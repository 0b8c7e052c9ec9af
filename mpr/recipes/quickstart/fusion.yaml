# The quickstart: a scaled-down LRFusionPR (LiDAR + scanning radar, polar cross-attention,
# NetVLAD, structure-aware distillation) that trains on a CPU in a few minutes. Its data is the
# synthetic town written by `mpr data synth data/quickstart --preset quickstart --format mulran`.
# `mpr quickstart` runs all of it; `mpr train quickstart/fusion` trains it alone.
name: quickstart
seed: 0
device: auto
precision: fp32
sensors:
  lidar:
    # 64 range rows x 256 azimuth columns over 60 m (the paper: 200 x 900 over 80 m).
    representation: {name: polar_bev, rows: 64, cols: 256, max_range: 60.0, z_min: -1.5}
    # circular azimuth padding: a turn by a multiple of the total stride (16 columns) gives the
    # same descriptor (lrfusionpr/base keeps the reference's zero padding)
    encoder: {name: resnet, depth: 18, stages: 3, width: 16, azimuth_padding: circular}
  radar:
    # Scanning radar: 32 x 128, so two radar stages reach the LiDAR's 4 x 16 feature grid.
    representation: {name: polar_bev, rows: 32, cols: 128, max_range: 60.0}
    encoder: {name: resnet, depth: 18, stages: 2, width: 16, stem_relu: false,
              azimuth_padding: circular}
branches:
  fusion:
    inputs: [lidar, radar]
    fuser: {name: polar_cross_attention, dim: 32, heads: 4, azimuth_padding: circular}
    aggregator: {name: netvlad, clusters: 16, dim: 128}
  radar:
    inputs: [radar]
    aggregator: {name: netvlad, clusters: 8, dim: 128}
descriptor: [fusion, radar]
# The triplet hinge averaged over the 10 negatives, not the hardest one (the paper's lazy
# triplet): with the hardest of 10 mined negatives, the LiDAR-only and radar-only models
# collapsed (every descriptor equal, loss pinned at the margin); see docs/training.md. A second
# triplet term on the radar branch alone keeps the radar half of the descriptor as good as a
# radar-only model, which is what carries the fusion model through dense fog
# (docs/results/training.md).
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
  - {name: triplet, weight: 1.0, margin: 0.5, on: radar}
  - {name: structure_aware, weight: 5.0, teacher: fusion, student: radar, beta: 0.0002}
data:
  cache: data/quickstart/.mpr-cache
  positive_radius: 9.0
  negative_radius: 18.0
  test_radius: 9.0
  train:
    # the last 15 % of Sim02 are validation queries (validation AR@1 per epoch, best.pt)
    {name: mulran, root: data/quickstart, split: generic, part: train, test_centres: [],
     database_sequences: [Sim01], query_sequences: [Sim02], val_fraction: 0.15}
  test:
    town:
      {name: mulran, root: data/quickstart, split: generic, part: test, test_centres: [],
       database_sequences: [Sim01], query_sequences: [Sim03]}
# No positional embeddings (the paper adds them): with few epochs on a small town, a CNN +
# NetVLAD without them is rotation invariant by construction, which the queries driven in the
# opposite direction need; lr 1e-3 (the paper: 5e-5 for 12 epochs on ~7000 queries).
train:
  epochs: 8
  batch_size: 8
  negatives: 10
  lr: 1.0e-3
  scheduler: {step_size: 4, gamma: 0.5}
  # fog on half of the training queries (the test conditions use other visibilities)
  augment:
    rotation: true
    translation: 0.0
    weather:
      - {name: fog, visibility: 40}
      - {name: fog, visibility: 80}
      - {name: fog, visibility: 150}
    weather_probability: 0.5
  output: runs
eval:
  recall_at: [1, 5, 10, 20]
  # The weather rows of the quickstart table (`mpr quickstart --weather` replaces them).
  query_augmentations:
    - {name: fog, preset: mulran}
    - {name: fog, visibility: 50}
