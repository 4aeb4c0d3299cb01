"""Slow, independent references for the geometry tests.

Nothing here uses ``swarm.domain.geometry``: free space is rebuilt from the raw
boundary and obstacle vertices, and visibility is computed by set algebra in
shapely (disk, free space, shadows) or by brute-force segment tests on a grid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import Point, Polygon

DISK_QUAD_SEGS = 512  # a 2048-gon: relative area error about 1.6e-6
_FAN_STEPS = 16  # points on the far arc of a shadow; the wedge is < pi, so < 11.25 degrees apart


def raw_edges(boundary: np.ndarray, obstacles: Sequence[np.ndarray]) -> np.ndarray:
    """(E, 2, 2) every edge of the boundary and of each obstacle, as written."""
    rings = [np.asarray(boundary, dtype=float)] + [np.asarray(o, dtype=float) for o in obstacles]
    return np.concatenate([np.stack([r, np.roll(r, -1, axis=0)], axis=1) for r in rings])


def free_space(boundary: np.ndarray, obstacles: Sequence[np.ndarray]) -> shapely.Geometry:
    """Boundary minus each obstacle, one at a time."""
    free: shapely.Geometry = Polygon(boundary)
    for o in obstacles:
        free = free.difference(Polygon(o))
    return free


def _shadow(p: np.ndarray, a: np.ndarray, b: np.ndarray, far: float) -> Polygon | None:
    """The region behind edge (a, b) seen from p, out to distance ``far``.

    This is the quadrilateral [a, b, p + (b-p)K, p + (a-p)K] with its far side
    replaced by a fan of points at distance ``far``, so it still covers the
    whole range disk when p is nearly on the edge's line (wedge angle near pi),
    where a single far chord would pass close to p. None when p is collinear
    with the edge (the shadow is degenerate).
    """
    da, db = a - p, b - p
    cross = da[0] * db[1] - da[1] * db[0]
    if abs(cross) <= 1e-12 * float(np.hypot(*da)) * float(np.hypot(*db)):  # |sin| of the angle at p
        return None
    phi_a, phi_b = math.atan2(da[1], da[0]), math.atan2(db[1], db[0])
    delta = math.remainder(phi_a - phi_b, 2.0 * math.pi)  # the short way round, |delta| < pi
    phi = phi_b + delta * np.linspace(0.0, 1.0, _FAN_STEPS + 1)
    fan = p + far * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return Polygon(np.concatenate([[a, b], fan]))


def visibility_reference(
    boundary: np.ndarray, obstacles: Sequence[np.ndarray], position: Sequence[float] | np.ndarray, r: float
) -> shapely.Geometry:
    """(disk(p, r) intersected with free space) minus the shadows of every edge; p = position."""
    p = np.asarray(position, dtype=float)
    free = free_space(boundary, obstacles)
    if not free.covers(Point(p)):
        return Polygon()  # the segment from p to anything starts outside free space
    edges = raw_edges(boundary, obstacles)
    reach = float(np.max(np.hypot(*(edges.reshape(-1, 2) - p).T)))
    far = 2.0 * max(r, reach)  # beyond every endpoint and well beyond the disk
    seen = Point(p).buffer(r, quad_segs=DISK_QUAD_SEGS).intersection(free)
    shadows = [s for a, b in edges if (s := _shadow(p, a, b, far)) is not None]
    if shadows:
        seen = seen.difference(shapely.union_all(shadows))
    return seen


def covered_fraction_raster(
    boundary: np.ndarray,
    obstacles: Sequence[np.ndarray],
    positions: np.ndarray,
    ranges: np.ndarray,
    *,
    n: int,
) -> float:
    """Fraction of an n x n grid of free points seen by some robot, by exact segment tests.

    A grid point q is covered when |q - p| < r for some robot p and the segment
    p-q crosses or touches no boundary or obstacle edge (so a robot must not stand
    on an edge). The grid is offset by odd fractions of a cell so that no point
    lands on a wall at a round coordinate.
    """
    xs, ys = np.asarray(boundary, dtype=float).T
    u = (np.arange(n) + 0.5 + 0.1234567) / n
    v = (np.arange(n) + 0.5 - 0.0765432) / n
    gx, gy = np.meshgrid(xs.min() + u * (xs.max() - xs.min()), ys.min() + v * (ys.max() - ys.min()))
    q = np.stack([gx.ravel(), gy.ravel()], axis=1)
    q = q[shapely.contains_xy(free_space(boundary, obstacles), q[:, 0], q[:, 1])]
    edges = raw_edges(boundary, obstacles)
    a, b = edges[None, :, 0], edges[None, :, 1]  # (1, E, 2)

    def orient(o: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Twice the signed area of triangle (o, s, t), broadcast over leading axes."""
        return np.asarray((s[..., 0] - o[..., 0]) * (t[..., 1] - o[..., 1]) - (s[..., 1] - o[..., 1]) * (t[..., 0] - o[..., 0]))

    covered = np.zeros(len(q), dtype=bool)
    for p, r in zip(np.asarray(positions, dtype=float), np.asarray(ranges, dtype=float)):
        near = np.einsum("ij,ij->i", q - p, q - p) < r * r
        qq = q[near][:, None, :]  # (G, 1, 2)
        pp = p[None, None, :]
        crosses = (orient(pp, qq, a) * orient(pp, qq, b) <= 0.0) & (orient(a, b, pp) * orient(a, b, qq) <= 0.0)
        hits = crosses.any(axis=1)
        idx = np.flatnonzero(near)
        covered[idx[~hits]] = True
    return float(covered.mean())
