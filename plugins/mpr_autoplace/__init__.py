"""AutoPlace (Cai et al., ICRA 2022) as an mpr plugin: a Cartesian BEV of single-chip radar
points after dynamic point removal by compensated radial velocity, and the re-ranking of the
best matches by their RCS histograms."""
