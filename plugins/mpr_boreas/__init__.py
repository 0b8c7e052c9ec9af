"""mpr plugin: the Boreas dataset (Navtech CIR304-H polar radar + Velodyne Alpha-Prime)."""
