"""mpr plugin: lrfusionpr."""
