"""mpr plugin: polar_bev."""
