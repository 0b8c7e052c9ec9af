"""Surface materials: how each primitive looks to a LiDAR and to a radar."""

from __future__ import annotations

import numpy as np

#: Material names, indexed by material id.
NAMES: tuple[str, ...] = (
    "concrete",  # building facades
    "glass",  # shop fronts (bright to radar, dark to LiDAR)
    "metal",  # poles, street lights
    "car",  # vehicle bodies
    "wood",  # tree trunks
    "foliage",  # tree crowns: porous to LiDAR, partly transparent to radar
    "fence",  # wire fences: porous
    "wall",  # low masonry walls
    "barrier",  # construction barriers (session-dependent objects)
)
CONCRETE, GLASS, METAL, CAR, WOOD, FOLIAGE, FENCE, WALL, BARRIER = range(len(NAMES))

#: LiDAR reflectivity in [0, 1] (intensity at normal incidence).
LIDAR_REFLECTIVITY = np.array([0.35, 0.08, 0.75, 0.55, 0.25, 0.18, 0.45, 0.30, 0.90])
#: Probability that a LiDAR ray crossing the primitive returns from it (1 = opaque).
LIDAR_OPACITY = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.55, 0.35, 1.0, 1.0])
#: Radar cross-section of a patch seen at normal incidence, dBsm.
RADAR_RCS = np.array([8.0, 14.0, 18.0, 12.0, 2.0, -6.0, 4.0, 6.0, 10.0])
#: Fraction of radar power that passes through the primitive (0 = blocks everything).
RADAR_TRANSMISSION = np.array([0.0, 0.0, 0.0, 0.0, 0.1, 0.55, 0.6, 0.0, 0.0])
#: Exponent of the incidence cosine in the radar return (0 = diffuse, large = specular).
RADAR_SPECULARITY = np.array([0.6, 2.0, 0.4, 1.0, 0.3, 0.0, 0.3, 0.6, 0.8])
