"""mpr plugin: oxford."""
