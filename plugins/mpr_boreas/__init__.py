"""mpr plugin: boreas."""
