"""mpr plugin: the Oxford Radar RobotCar dataset (Navtech polar radar + Velodyne HDL-32E)."""
