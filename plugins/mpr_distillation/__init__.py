"""mpr plugin: distillation."""
