"""mpr plugin: weather."""
