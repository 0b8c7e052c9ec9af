"""An example third-party mpr plugin: a spherical range-image representation."""
