"""mpr plugin: the nuScenes dataset (LIDAR_TOP and five radars), read without the devkit."""
