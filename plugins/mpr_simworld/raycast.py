"""Vectorised ray casting from one origin against vertical prisms and the ground plane.

Rays are a grid of azimuths x elevations sharing one origin (a sensor). Each primitive's
footprint subtends an interval of azimuths seen from the origin, so only the (azimuth,
primitive) pairs inside those intervals are intersected in 2-D (a pair list built with
``np.repeat``); every pair is then tested against every elevation in the (horizontal
distance, height) plane. No Python loop runs over rays or primitives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .primitives import BOX, CYLINDER, Prisms

_EPS = 1e-6


@dataclass(frozen=True)
class AzimuthGrid:
    """Uniform azimuths ``start + k * step`` for k < count (world frame, radians, CCW).

    ``2 pi / step`` must be an integer so a grid can wrap around.
    """

    start: float
    step: float
    count: int

    def __post_init__(self) -> None:
        full = 2 * math.pi / self.step
        if self.step <= 0 or abs(full - round(full)) > 1e-6 or self.count > round(full):
            raise ValueError(f"azimuth step {self.step} must divide 2 pi and count <= 2 pi / step")

    @property
    def full_count(self) -> int:
        return int(round(2 * math.pi / self.step))

    def angles(self) -> np.ndarray:
        return self.start + self.step * np.arange(self.count)


@dataclass
class Hits:
    """Every ray-primitive intersection (one row per hit).

    ``s`` is the horizontal distance from the origin to the entry point; ``prim`` indexes the
    scene's primitives; ``normal`` is the outward unit normal of the face hit.
    """

    beam: np.ndarray
    col: np.ndarray
    s: np.ndarray
    prim: np.ndarray
    normal: np.ndarray


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _azimuth_intervals(
    prims: Prisms, origin: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre azimuth and (lo, hi) offsets of every footprint as seen from ``origin``."""
    rel = prims.center - origin[None, :2]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    centre = np.arctan2(rel[:, 1], rel[:, 0])
    lo = np.zeros(len(prims))
    hi = np.zeros(len(prims))
    box = prims.kind == BOX
    if box.any():
        corners = prims.select(box).corners() - origin[None, None, :2]
        off = _wrap(np.arctan2(corners[..., 1], corners[..., 0]) - centre[box, None])
        lo[box], hi[box] = off.min(1), off.max(1)
        # Origin inside a footprint: the whole circle.
        c, s = np.cos(prims.yaw[box]), np.sin(prims.yaw[box])
        lx = c * -rel[box, 0] + s * -rel[box, 1]
        ly = -s * -rel[box, 0] + c * -rel[box, 1]
        inside = (np.abs(lx) <= prims.half[box, 0]) & (np.abs(ly) <= prims.half[box, 1])
        idx = np.flatnonzero(box)[inside]
        lo[idx], hi[idx] = -np.pi, np.pi
    cyl = prims.kind == CYLINDER
    if cyl.any():
        r = prims.half[cyl, 0]
        half = np.arcsin(np.clip(r / np.maximum(dist[cyl], _EPS), 0.0, 1.0))
        half = np.where(dist[cyl] <= r, np.pi, half)
        lo[cyl], hi[cyl] = -half, half
    return centre, lo, hi


def intersect(
    prims: Prisms,
    origin: np.ndarray,
    grid: AzimuthGrid,
    tan_elevation: np.ndarray,
    max_range: float,
) -> Hits:
    """All intersections of the rays (``grid`` x ``tan_elevation``) from ``origin`` (x, y, z)."""
    origin = np.asarray(origin, np.float64)
    tan_e = np.asarray(tan_elevation, np.float64)
    tan_e = np.where(np.abs(tan_e) < 1e-9, 1e-9, tan_e)
    near = np.hypot(*(prims.center - origin[None, :2]).T) - prims.bounding_radius() < max_range
    index = np.flatnonzero(near)
    prims = prims.select(index)
    if len(prims) == 0:
        return _no_hits()
    centre, lo, hi = _azimuth_intervals(prims, origin)
    a_lo = (centre + lo - grid.start) % (2 * np.pi)
    k_lo = np.ceil(a_lo / grid.step - 1e-9).astype(np.int64)
    k_hi = np.floor((a_lo + (hi - lo)) / grid.step + 1e-9).astype(np.int64)
    counts = np.maximum(k_hi - k_lo + 1, 0)
    counts = np.minimum(counts, grid.full_count)
    pair_prim = np.repeat(np.arange(len(prims)), counts)
    starts = np.repeat(np.cumsum(counts) - counts, counts)
    k = (k_lo[pair_prim] + np.arange(len(pair_prim)) - starts) % grid.full_count
    keep = k < grid.count
    pair_prim, k = pair_prim[keep], k[keep]
    ang = grid.start + grid.step * k
    ux, uy = np.cos(ang), np.sin(ang)

    s_in = np.full(len(k), np.inf)
    s_out = np.full(len(k), -np.inf)
    nx = np.zeros(len(k))
    ny = np.zeros(len(k))
    with np.errstate(divide="ignore", invalid="ignore"):
        box = prims.kind[pair_prim] == BOX
        if box.any():
            p = pair_prim[box]
            c, s = np.cos(prims.yaw[p]), np.sin(prims.yaw[p])
            ox, oy = origin[0] - prims.center[p, 0], origin[1] - prims.center[p, 1]
            lx, ly = c * ox + s * oy, -s * ox + c * oy
            vx, vy = c * ux[box] + s * uy[box], -s * ux[box] + c * uy[box]
            hx, hy = prims.half[p, 0], prims.half[p, 1]
            tx1, tx2 = (-hx - lx) / vx, (hx - lx) / vx
            ty1, ty2 = (-hy - ly) / vy, (hy - ly) / vy
            txn, txf = np.minimum(tx1, tx2), np.maximum(tx1, tx2)
            tyn, tyf = np.minimum(ty1, ty2), np.maximum(ty1, ty2)
            s_in[box] = np.maximum(txn, tyn)
            s_out[box] = np.minimum(txf, tyf)
            on_x = txn > tyn
            lnx = np.where(on_x, -np.sign(vx), 0.0)
            lny = np.where(on_x, 0.0, -np.sign(vy))
            nx[box], ny[box] = c * lnx - s * lny, s * lnx + c * lny
        cyl = ~box
        if cyl.any():
            p = pair_prim[cyl]
            px, py = origin[0] - prims.center[p, 0], origin[1] - prims.center[p, 1]
            r = prims.half[p, 0]
            b = px * ux[cyl] + py * uy[cyl]
            disc = b * b - (px * px + py * py - r * r)
            root = np.sqrt(np.where(disc >= 0, disc, np.nan))
            s_in[cyl] = np.where(disc >= 0, -b - root, np.inf)
            s_out[cyl] = np.where(disc >= 0, -b + root, -np.inf)
            nx[cyl] = (px + s_in[cyl] * ux[cyl]) / r
            ny[cyl] = (py + s_in[cyl] * uy[cyl]) / r
    ok2d = (s_in <= s_out) & (s_out > _EPS) & (s_in < max_range)
    pair_prim, k, s_in, s_out, nx, ny = (a[ok2d] for a in (pair_prim, k, s_in, s_out, nx, ny))

    # Vertical test of every pair against every elevation.
    dz_lo = (prims.z[pair_prim, 0] - origin[2])[:, None]
    dz_hi = (prims.z[pair_prim, 1] - origin[2])[:, None]
    za, zb = dz_lo / tan_e[None], dz_hi / tan_e[None]
    s_zlo, s_zhi = np.minimum(za, zb), np.maximum(za, zb)
    s_hit = np.maximum(s_in[:, None], s_zlo)
    ok = (s_hit <= np.minimum(s_out[:, None], s_zhi)) & (s_hit > _EPS)
    pi, bi = np.nonzero(ok)
    side = s_in[pi] >= s_zlo[pi, bi]
    up = np.where(tan_e[bi] < 0, 1.0, -1.0)
    normal = np.stack(
        [np.where(side, nx[pi], 0.0), np.where(side, ny[pi], 0.0), np.where(side, 0.0, up)], 1
    )
    return Hits(
        beam=bi.astype(np.int64),
        col=k[pi],
        s=s_hit[pi, bi],
        prim=index[pair_prim[pi]],
        normal=normal,
    )


def _no_hits() -> Hits:
    z = np.zeros(0, np.int64)
    return Hits(z, z, np.zeros(0), z, np.zeros((0, 3)))


def first_hits(
    hits: Hits,
    shape: tuple[int, int],
    opacity: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nearest hit of every ray: (s, prim, normal) arrays of ``shape`` (beams, cols).

    ``opacity`` (per hit, in [0, 1]) lets a ray pass a porous primitive with probability
    1 - opacity (``rng`` draws it). Rays without a hit get s = inf and prim = -1.
    """
    s = hits.s
    if opacity is not None and rng is not None and len(s):
        s = np.where(rng.random(len(s)) < opacity, s, np.inf)
    ray = hits.beam * shape[1] + hits.col
    best = np.full(shape[0] * shape[1], np.inf)
    np.minimum.at(best, ray, s)
    winner = np.isfinite(s) & (s == best[ray])
    prim = np.full(best.size, -1, np.int64)
    normal = np.zeros((best.size, 3))
    prim[ray[winner]] = hits.prim[winner]
    normal[ray[winner]] = hits.normal[winner]
    return best.reshape(shape), prim.reshape(shape), normal.reshape(*shape, 3)
