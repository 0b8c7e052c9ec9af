"""A procedural town, deterministic from a seed.

The road network is a jittered grid of intersections with some streets removed, so blocks are
irregular. Street sides are lined with buildings drawn from a small library of templates
(some street sides repeat an earlier side's sequence, so places look alike without being
identical), street lights, trees, walls and fences; parking slots along the curbs are filled
differently in every session. Every session also gets a few construction barriers and loses a
few small objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from . import materials as mat
from .primitives import (
    BARRIER_,
    BUILDING,
    CROWN,
    FENCE_,
    PARKED,
    POLE,
    TRUNK,
    WALL_,
    Prisms,
)

#: Lateral offsets of lane centres from the road centre line (right-hand traffic), metres.
LANES: tuple[float, ...] = (1.75, 5.25)
PARKING_OFFSET = 7.0
CAR_LENGTH, CAR_WIDTH, CAR_HEIGHT = 4.5, 1.8, 1.5

#: Building templates: (frontage, depth, height) in metres.
TEMPLATES = np.array(
    [
        [12.0, 10.0, 7.0],
        [20.0, 14.0, 12.0],
        [30.0, 18.0, 22.0],
        [8.0, 9.0, 5.0],
        [16.0, 16.0, 30.0],
        [25.0, 12.0, 9.0],
        [10.0, 20.0, 15.0],
    ]
)


@dataclass(frozen=True)
class WorldConfig:
    """Size and density of the town."""

    blocks_x: int = 4  # blocks along x
    blocks_y: int = 3  # blocks along y
    block_min: float = 70.0  # smallest block edge, metres
    block_max: float = 120.0  # largest block edge, metres
    jitter: float = 7.0  # random displacement of intersections, metres
    drop_streets: float = 0.15  # fraction of interior streets removed
    road_half_width: float = 8.0  # centre line to curb, metres
    repeat_sides: float = 0.35  # probability that a street side copies an earlier one
    tree_streets: float = 0.5  # fraction of streets lined with trees
    parked_fill: float = 0.45  # probability that a parking slot holds a car


@dataclass
class RoadNetwork:
    """Intersections (nodes) joined by straight streets (edges)."""

    nodes: np.ndarray  # K x 2
    edges: np.ndarray  # E x 2 node indices
    half_width: float

    @property
    def segments(self) -> np.ndarray:
        """E x 2 x 2: start and end point of every street."""
        return self.nodes[self.edges]

    def total_length(self) -> float:
        seg = self.segments
        return float(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1).sum())

    def incident(self, node: int) -> np.ndarray:
        """Indices of the edges touching ``node``."""
        return np.flatnonzero((self.edges == node).any(axis=1))


@dataclass
class World:
    """The town: static primitives, optional small objects, parking slots, roads."""

    config: WorldConfig
    roads: RoadNetwork
    static: Prisms  # always present
    optional: Prisms  # each present in a session with high probability
    barriers: Prisms  # each present in a session with low probability
    slots: np.ndarray  # P x 3: parking slot x, y, yaw
    seed: int = 0
    extent: tuple[float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0))

    def scene(self, session: int, change: float = 1.0) -> Prisms:
        """The static scene of one session: parked cars and optional objects drawn per session.

        ``change`` scales how much sessions differ (0 = every session identical to session 0).
        """
        rng = np.random.default_rng([self.seed, 7919, session])
        base = np.random.default_rng([self.seed, 7919, 0])
        keep = base.random(len(self.optional)) < 0.97
        flip = rng.random(len(self.optional)) < 0.06 * change
        optional = self.optional.select(keep ^ flip if session else keep)
        barriers = self.barriers.select(rng.random(len(self.barriers)) < 0.3 * change)
        filled = base.random(len(self.slots)) < self.config.parked_fill
        moved = rng.random(len(self.slots)) < 0.35 * change
        filled = np.where(moved & (session > 0), rng.random(len(self.slots)) < 0.45, filled)
        slots = self.slots[filled]
        shift = rng.normal(0.0, 0.25, size=len(slots)) if session else np.zeros(len(slots))
        yaw = slots[:, 2]
        centre = slots[:, :2] + shift[:, None] * np.stack([np.cos(yaw), np.sin(yaw)], 1)
        cars = Prisms.boxes(
            centre, yaw, CAR_LENGTH, CAR_WIDTH, 0.2, CAR_HEIGHT, mat.CAR, PARKED
        )
        return Prisms.concat([self.static, optional, barriers, cars])


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """M x E distances from points (M x 2) to segments (E x 2 x 2)."""
    a, b = segments[:, 0], segments[:, 1]
    ab = b - a
    ap = points[:, None, :] - a[None]
    t = np.clip((ap * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12)[None], 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=-1)


def _road_network(cfg: WorldConfig, rng: np.random.Generator) -> RoadNetwork:
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(cfg.block_min, cfg.block_max, cfg.blocks_x))])
    ys = np.concatenate([[0.0], np.cumsum(rng.uniform(cfg.block_min, cfg.block_max, cfg.blocks_y))])
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    nodes = np.stack([gx.ravel(), gy.ravel()], 1) + rng.uniform(
        -cfg.jitter, cfg.jitter, (gx.size, 2)
    )
    nx, ny = len(xs), len(ys)
    idx = np.arange(nx * ny).reshape(nx, ny)
    horizontal = np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], 1)
    vertical = np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1)
    edges = np.concatenate([horizontal, vertical])
    # Remove interior streets at random while the network stays connected.
    border = np.isin(edges, np.concatenate([idx[0], idx[-1], idx[:, 0], idx[:, -1]])).all(1)
    keep = np.ones(len(edges), bool)
    for e in rng.permutation(np.flatnonzero(~border))[: int(cfg.drop_streets * len(edges))]:
        keep[e] = False
        kept = edges[keep]
        graph = coo_matrix((np.ones(len(kept)), (kept[:, 0], kept[:, 1])), shape=(nx * ny,) * 2)
        if connected_components(graph, directed=False)[0] > 1:
            keep[e] = True
    return RoadNetwork(nodes, edges[keep], cfg.road_half_width)


def _street_frame(seg: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    d = seg[1] - seg[0]
    length = float(np.linalg.norm(d))
    u = d / length
    return u, np.array([-u[1], u[0]]), length


def _buildings(
    roads: RoadNetwork, cfg: WorldConfig, rng: np.random.Generator
) -> Prisms:
    centres, yaws, dims = [], [], []
    sides: list[np.ndarray] = []
    for seg in roads.segments:
        u, n, length = _street_frame(seg)
        for side in (1.0, -1.0):
            if sides and rng.random() < cfg.repeat_sides:
                seq = sides[int(rng.integers(len(sides)))]
            else:
                seq = rng.integers(len(TEMPLATES), size=24)
                sides.append(seq)
            pos = cfg.road_half_width + 4.0
            along = 14.0 + rng.uniform(0, 4)
            for t in seq:
                front, depth, height = TEMPLATES[t] * rng.uniform(0.92, 1.08, 3)
                if along + front > length - 14.0:
                    break
                setback = pos + rng.uniform(0.0, 2.5)
                c = seg[0] + u * (along + front / 2) + side * n * (setback + depth / 2)
                centres.append(c)
                yaws.append(np.arctan2(u[1], u[0]))
                dims.append((front, depth, height))
                along += front + rng.choice([0.0, 0.0, 2.0, 6.0, 12.0])
    if not centres:
        return Prisms.empty()
    dims_a = np.array(dims)
    material = np.where(rng.random(len(dims_a)) < 0.2, mat.GLASS, mat.CONCRETE)
    boxes = Prisms.boxes(
        np.array(centres), np.array(yaws), dims_a[:, 0], dims_a[:, 1], 0.0, dims_a[:, 2],
        material, BUILDING,
    )
    # Drop buildings that reach into any street (at block corners).
    pts = np.concatenate([boxes.corners(), boxes.center[:, None]], 1).reshape(-1, 2)
    clearance = point_segment_distance(pts, roads.segments).min(1).reshape(len(boxes), 5)
    return boxes.select(clearance.min(1) > cfg.road_half_width + 1.5)


def _street_furniture(
    roads: RoadNetwork, cfg: WorldConfig, rng: np.random.Generator
) -> tuple[Prisms, Prisms, np.ndarray]:
    """Optional objects (poles, trees, walls, fences), barriers and parking slots."""
    parts: list[Prisms] = []
    barriers: list[Prisms] = []
    slots: list[np.ndarray] = []
    hw = cfg.road_half_width
    for seg in roads.segments:
        u, n, length = _street_frame(seg)
        yaw = np.arctan2(u[1], u[0])
        side = rng.choice([-1.0, 1.0])
        # Street lights on one side.
        s = np.arange(10.0 + rng.uniform(0, 8), length - 10.0, rng.uniform(22.0, 34.0))
        parts.append(
            Prisms.cylinders(
                seg[0] + s[:, None] * u + side * (hw + 1.0) * n, 0.13, 0.0,
                rng.uniform(6.0, 8.5), mat.METAL, POLE,
            )
        )
        if rng.random() < cfg.tree_streets:
            for tside in (-1.0, 1.0):
                s = np.arange(12.0, length - 12.0, rng.uniform(8.0, 14.0))
                s = s + rng.uniform(-1.0, 1.0, len(s))
                xy = seg[0] + s[:, None] * u + tside * (hw + 2.2) * n
                parts.append(Prisms.cylinders(xy, 0.22, 0.0, 3.2, mat.WOOD, TRUNK))
                parts.append(
                    Prisms.cylinders(
                        xy, rng.uniform(1.4, 2.8, len(s)), rng.uniform(2.2, 3.0, len(s)),
                        rng.uniform(5.5, 9.0, len(s)), mat.FOLIAGE, CROWN,
                    )
                )
        # Walls and fences in short runs at the back of the sidewalk.
        for _ in range(int(rng.integers(0, 3))):
            run = rng.uniform(8.0, 30.0)
            start = rng.uniform(12.0, max(12.0, length - 12.0 - run))
            if start + run > length - 12.0:
                continue
            wside = rng.choice([-1.0, 1.0])
            c = seg[0] + u * (start + run / 2) + wside * n * (hw + 3.2)
            if rng.random() < 0.5:
                parts.append(
                    Prisms.boxes(c[None], yaw, run, 0.25, 0.0, rng.uniform(1.2, 2.6), mat.WALL,
                                 WALL_)
                )
            else:
                parts.append(
                    Prisms.boxes(c[None], yaw, run, 0.08, 0.0, rng.uniform(1.5, 2.2), mat.FENCE,
                                 FENCE_)
                )
        # Parking slots along both curbs; a construction barrier now and then.
        for pside in (-1.0, 1.0):
            s = np.arange(14.0, length - 14.0, 6.5)
            xy = seg[0] + s[:, None] * u + pside * PARKING_OFFSET * n
            slots.append(np.column_stack([xy, np.full(len(s), yaw)]))
            if rng.random() < 0.4:
                along = rng.uniform(15.0, max(15.0, length - 15.0))
                c = seg[0] + u * along + pside * (hw + 0.8) * n
                barriers.append(Prisms.boxes(c[None], yaw, 3.0, 0.6, 0.0, 1.1, mat.BARRIER,
                                             BARRIER_))
    return Prisms.concat(parts), Prisms.concat(barriers), np.concatenate(slots)


def generate_world(seed: int, config: WorldConfig | None = None) -> World:
    """The town of ``seed`` (same seed and config: same world, bit for bit)."""
    cfg = config or WorldConfig()
    rng = np.random.default_rng([seed, 104729])
    roads = _road_network(cfg, rng)
    buildings = _buildings(roads, cfg, rng)
    optional, barriers, slots = _street_furniture(roads, cfg, rng)
    lo = roads.nodes.min(0) - 60.0
    hi = roads.nodes.max(0) + 60.0
    return World(cfg, roads, buildings, optional, barriers, slots, seed,
                 (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))
