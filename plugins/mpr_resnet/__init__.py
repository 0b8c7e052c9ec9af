"""mpr plugin: resnet."""
