"""The world as arrays of primitives: vertical prisms (oriented boxes and cylinders).

Buildings, cars, walls and fences are oriented boxes; poles, trunks and tree crowns are
vertical cylinders. The ground is the plane z = 0. Every primitive has a material id
(``materials.py``) and a planar velocity (zero for static objects).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

BOX, CYLINDER = 0, 1

#: Object categories (``Prisms.category``).
CATEGORIES: tuple[str, ...] = (
    "building",
    "pole",
    "trunk",
    "crown",
    "wall",
    "fence",
    "parked_car",
    "moving_car",
    "barrier",
)
BUILDING, POLE, TRUNK, CROWN, WALL_, FENCE_, PARKED, MOVING, BARRIER_ = range(len(CATEGORIES))


@dataclass
class Prisms:
    """N vertical prisms.

    ``half`` is (half length along ``yaw``, half width) for boxes and (radius, radius) for
    cylinders; ``z`` is (bottom, top) in metres; ``velocity`` is the planar velocity (m/s).
    """

    kind: np.ndarray
    center: np.ndarray
    yaw: np.ndarray
    half: np.ndarray
    z: np.ndarray
    material: np.ndarray
    category: np.ndarray
    velocity: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.shape[0])

    @classmethod
    def empty(cls) -> Prisms:
        return cls(
            kind=np.zeros(0, np.int8),
            center=np.zeros((0, 2)),
            yaw=np.zeros(0),
            half=np.zeros((0, 2)),
            z=np.zeros((0, 2)),
            material=np.zeros(0, np.int16),
            category=np.zeros(0, np.int8),
            velocity=np.zeros((0, 2)),
        )

    @classmethod
    def boxes(
        cls,
        center: np.ndarray,
        yaw: np.ndarray,
        length: np.ndarray,
        width: np.ndarray,
        bottom: np.ndarray,
        top: np.ndarray,
        material: int | np.ndarray,
        category: int,
    ) -> Prisms:
        """Oriented boxes from full lengths and widths."""
        n = len(center)
        return cls(
            kind=np.full(n, BOX, np.int8),
            center=np.asarray(center, np.float64).reshape(n, 2),
            yaw=np.broadcast_to(np.asarray(yaw, np.float64), (n,)).copy(),
            half=np.stack([np.broadcast_to(length, (n,)), np.broadcast_to(width, (n,))], 1) / 2,
            z=np.stack([np.broadcast_to(bottom, (n,)), np.broadcast_to(top, (n,))], 1).astype(
                np.float64
            ),
            material=np.broadcast_to(np.asarray(material, np.int16), (n,)).copy(),
            category=np.full(n, category, np.int8),
            velocity=np.zeros((n, 2)),
        )

    @classmethod
    def cylinders(
        cls,
        center: np.ndarray,
        radius: np.ndarray,
        bottom: np.ndarray,
        top: np.ndarray,
        material: int,
        category: int,
    ) -> Prisms:
        """Vertical cylinders."""
        n = len(center)
        r = np.broadcast_to(np.asarray(radius, np.float64), (n,))
        return cls(
            kind=np.full(n, CYLINDER, np.int8),
            center=np.asarray(center, np.float64).reshape(n, 2),
            yaw=np.zeros(n),
            half=np.stack([r, r], 1),
            z=np.stack([np.broadcast_to(bottom, (n,)), np.broadcast_to(top, (n,))], 1).astype(
                np.float64
            ),
            material=np.full(n, material, np.int16),
            category=np.full(n, category, np.int8),
            velocity=np.zeros((n, 2)),
        )

    def select(self, mask: np.ndarray) -> Prisms:
        """The primitives where ``mask`` (boolean or index array) selects."""
        return Prisms(**{f.name: getattr(self, f.name)[mask] for f in fields(self)})

    @staticmethod
    def concat(parts: list[Prisms]) -> Prisms:
        parts = [p for p in parts if len(p)] or [Prisms.empty()]
        return Prisms(
            **{
                f.name: np.concatenate([getattr(p, f.name) for p in parts])
                for f in fields(Prisms)
            }
        )

    def bounding_radius(self) -> np.ndarray:
        """Radius of each primitive's footprint's enclosing circle."""
        return np.hypot(self.half[:, 0], self.half[:, 1]) * (self.kind == BOX) + self.half[
            :, 0
        ] * (self.kind == CYLINDER)

    def corners(self) -> np.ndarray:
        """N x 4 x 2 footprint corners (cylinders: their bounding square)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], np.float64)
        local = signs[None] * self.half[:, None, :]
        x = local[..., 0] * c[:, None] - local[..., 1] * s[:, None]
        y = local[..., 0] * s[:, None] + local[..., 1] * c[:, None]
        return self.center[:, None, :] + np.stack([x, y], -1)
