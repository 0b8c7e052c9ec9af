"""mpr plugin: NetVLAD ("Loupe") and GeM aggregators."""
