"""mpr plugin: nuscenes."""
