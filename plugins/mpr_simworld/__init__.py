"""mpr plugin: simworld, a procedural world with LiDAR and radar simulators.

It writes synthetic drives in the real nuScenes and MulRan formats (see ``docs/simworld.md``).
"""
