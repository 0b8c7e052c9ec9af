"""mpr plugin: simworld."""
