"""mpr plugin: LiDAR-radar fusers (polar cross-attention, concatenation)."""
