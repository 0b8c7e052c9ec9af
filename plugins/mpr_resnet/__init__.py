"""mpr plugin: ResNet18/34 encoders with torchvision-compatible parameter names."""
