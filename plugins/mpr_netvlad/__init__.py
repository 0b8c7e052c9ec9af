"""mpr plugin: netvlad."""
