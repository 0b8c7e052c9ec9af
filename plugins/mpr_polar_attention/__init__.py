"""mpr plugin: polar_attention."""
