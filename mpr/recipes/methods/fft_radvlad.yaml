# FFT-RadVLAD (Gadd and Newman, 2024) on the quickstart town: per azimuth, the magnitude of the
# range profile's Fourier transform (128 bins over 60 m -> 65 channels); NetVLAD over the
# azimuths, so a turn of the sensor leaves the descriptor unchanged. The VLAD is learned here
# (NetVLAD, triplet loss averaged over the negatives), as the quickstart's other models.
extends: quickstart/fusion
name: fft-radvlad
sensors:
  lidar: !delete
  radar:
    representation: {name: radial_profiles, bins: 128, azimuths: 128, max_range: 60.0, fft: true}
    encoder: {name: identity}
branches:
  fusion: !delete
  radar:
    inputs: [radar]
    aggregator: {name: netvlad, clusters: 16, dim: 128}
descriptor: [radar]
losses:
  - {name: triplet, weight: 1.0, margin: 0.5}
train:
  augment: {weather: []}  # fog changes only the LiDAR, which this model does not see
