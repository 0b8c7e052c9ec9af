"""Writers of the real dataset formats (reusable for test fixtures, see ``docs/simworld.md``)."""

from .mulran import MulRanWriter
from .nuscenes import NuScenesWriter, radar_pcd_bytes, yaw_quaternion

__all__ = ["MulRanWriter", "NuScenesWriter", "radar_pcd_bytes", "yaw_quaternion"]
