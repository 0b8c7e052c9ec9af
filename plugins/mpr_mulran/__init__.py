"""mpr plugin: mulran."""
