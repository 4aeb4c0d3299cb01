"""Planar geometry: free space, range-limited visibility, coverage J.

Everything here is in metres, in the world frame. Polygons cross this module's
boundary as ``(n, 2)`` float arrays of vertices (no repeated closing vertex) or
as shapely geometries.

The visibility polygon is computed by an *angular interval sweep*: the critical
directions seen from the robot are the directions to every edge endpoint in
range and to every point where an edge crosses the range circle. Between two
consecutive critical directions the first thing a ray meets is always the same
(one edge, or nothing within range), so one ray cast at the middle of each
interval identifies it, and the interval's piece of the boundary is then exact:
a straight piece of that edge (intersected analytically with the two bounding
rays) or an arc of the range circle (sampled at most ``ARC_STEP`` apart). The
only approximation is the chord of the arc, with relative area error below
``(ARC_STEP)**2 / 6`` (5e-5 at the default).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

__all__ = [
    "ARC_STEP",
    "World",
    "visibility_polygon",
    "coverage",
    "union_area",
    "as_polygon",
]

#: Largest angle (radians) between consecutive points sampled on the range circle.
ARC_STEP = 2.0 * math.pi / 360.0

_ANGLE_MERGE = 1e-12  # critical directions closer than this are one direction
_T_MIN = 1e-12  # hits closer than this (metres) are the robot's own edge
_PROBE = 1e-9  # step along a ray used to decide whether it starts into free space
_TANGENT = 1e-9  # hits this close to the range (relative) are treated as no hit


def as_polygon(vertices: np.ndarray | Sequence[Sequence[float]]) -> Polygon:
    """A shapely polygon from an ``(n, 2)`` vertex array (empty if n < 3)."""
    pts = np.asarray(vertices, dtype=float)
    if len(pts) < 3:
        return Polygon()
    return Polygon(pts)


@dataclass(frozen=True, eq=False)
class World:
    """The free space Omega: an outer boundary minus obstacles.

    Only robot-side code (sensing) and offline tools may hold a World; the
    coordinator never sees one.
    """

    boundary: np.ndarray  # (n, 2) metres
    obstacles: tuple[np.ndarray, ...] = ()
    free: Polygon = field(init=False)
    edges: np.ndarray = field(init=False)  # (E, 2, 2): start and end point of each edge
    vertices: np.ndarray = field(init=False)  # (V, 2)

    def __post_init__(self) -> None:
        outer = Polygon(self.boundary)
        holes = shapely.union_all([Polygon(o) for o in self.obstacles]) if self.obstacles else Polygon()
        # Boundary minus the union of obstacles, so touching or overlapping obstacles
        # become one hole and no sliver edge survives between them.
        free = outer.difference(holes) if not holes.is_empty else outer
        if isinstance(free, MultiPolygon):
            free = max(free.geoms, key=lambda g: g.area)
        free = shapely.geometry.polygon.orient(free, sign=1.0)
        rings = [np.asarray(free.exterior.coords)] + [np.asarray(r.coords) for r in free.interiors]
        edges = np.concatenate([np.stack([r[:-1], r[1:]], axis=1) for r in rings])
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "edges", edges)
        object.__setattr__(self, "vertices", edges[:, 0].copy())
        shapely.prepare(free)

    @property
    def area(self) -> float:
        """Area of the free space, square metres."""
        return float(self.free.area)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Which of ``points`` ((n, 2) metres) lie in free space (boundary included)."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        return np.asarray(shapely.intersects_xy(self.free, pts[:, 0], pts[:, 1]), dtype=bool)

    def clearance(self, point: Sequence[float]) -> float:
        """Distance from ``point`` to the nearest boundary or obstacle edge, metres."""
        return float(self.free.boundary.distance(shapely.Point(point)))


def _ray_hits(origin: np.ndarray, dirs: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First hit of each ray with the edges.

    origin: (2,), dirs: (R, 2) unit vectors, edges: (E, 2, 2).
    Returns (t, index): distance along each ray to the nearest edge crossed at
    t > _T_MIN (inf if none) and that edge's index (-1 if none).
    """
    a = edges[:, 0] - origin  # (E, 2)
    s = edges[:, 1] - edges[:, 0]  # (E, 2)
    # Solve origin + t*d = a0 + u*s  ->  t = cross(a, s)/cross(d, s), u = cross(a, d)/cross(d, s)
    den = dirs[:, 0:1] * s[None, :, 1] - dirs[:, 1:2] * s[None, :, 0]  # (R, E)
    num_t = a[None, :, 0] * s[None, :, 1] - a[None, :, 1] * s[None, :, 0]  # (1, E)
    num_u = a[None, :, 0] * dirs[:, 1:2] - a[None, :, 1] * dirs[:, 0:1]  # (R, E)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num_t / den
    # u * |den| (u in [0, 1] on the edge) compared, without dividing, with a slack of
    # _ANGLE_MERGE as seen from origin, so a ray through a shared vertex cannot slip
    # between its two edges. A fixed slack in u would be far wider than that, as an
    # angle, when origin is close to the endpoint: rays would hit edges they pass beside.
    abs_den = np.abs(den)
    u_den = num_u * np.sign(den)
    slack_a = _ANGLE_MERGE * np.hypot(a[:, 0], a[:, 1])
    slack_b = _ANGLE_MERGE * np.hypot(a[:, 0] + s[:, 0], a[:, 1] + s[:, 1])
    ok = (abs_den > 1e-15) & (u_den >= -slack_a) & (u_den <= abs_den + slack_b) & (t > _T_MIN)
    t = np.where(ok, t, np.inf)
    idx = np.argmin(t, axis=1)
    best = t[np.arange(len(dirs)), idx]
    return best, np.where(np.isfinite(best), idx, -1)


def _circle_crossings(origin: np.ndarray, r: float, edges: np.ndarray) -> np.ndarray:
    """Angles at which the edges cross the circle of radius r about origin."""
    a = edges[:, 0] - origin
    s = edges[:, 1] - edges[:, 0]
    qa = np.einsum("ij,ij->i", s, s)
    qb = 2.0 * np.einsum("ij,ij->i", a, s)
    qc = np.einsum("ij,ij->i", a, a) - r * r
    disc = qb * qb - 4.0 * qa * qc
    good = (disc > 0.0) & (qa > 0.0)
    qa, qb, qc, disc, a, s = qa[good], qb[good], qc[good], disc[good], a[good], s[good]
    sq = np.sqrt(disc)
    # Numerically stable roots of qa*u^2 + qb*u + qc = 0.
    q = -0.5 * (qb + np.copysign(sq, qb))
    with np.errstate(divide="ignore", invalid="ignore"):
        u1 = q / qa
        u2 = np.where(q != 0.0, qc / q, -qb / qa - u1)
    us = np.concatenate([u1, u2])
    aa = np.concatenate([a, a])
    ss = np.concatenate([s, s])
    keep = (us >= 0.0) & (us <= 1.0)
    pts = aa[keep] + us[keep, None] * ss[keep]
    return np.arctan2(pts[:, 1], pts[:, 0])


def visibility_polygon(world: World, position: Sequence[float] | np.ndarray, r: float) -> np.ndarray:
    """The range-limited visibility polygon of ``position`` in ``world``.

    position: (2,) metres; r: sensing range, metres.
    Returns an ``(n, 2)`` float array of vertices, counter-clockwise, of the
    set of points q with |q - p| < r whose segment to p lies in free space.
    A position outside free space sees nothing (an empty ``(0, 2)`` array).
    """
    p = np.asarray(position, dtype=float)
    if not world.contains(p[None])[0]:
        return np.empty((0, 2))
    edges = world.edges
    # Only edges that come within range can matter.
    a = edges[:, 0] - p
    s = edges[:, 1] - edges[:, 0]
    ss = np.einsum("ij,ij->i", s, s)
    u = np.clip(-np.einsum("ij,ij->i", a, s) / np.where(ss > 0, ss, 1.0), 0.0, 1.0)
    near = a + u[:, None] * s
    in_range = np.einsum("ij,ij->i", near, near) < r * r
    edges = edges[in_range]

    if len(edges) == 0:
        n = max(3, math.ceil(2.0 * math.pi / ARC_STEP))
        th = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
        return p + r * np.stack([np.cos(th), np.sin(th)], axis=1)

    ends = edges.reshape(-1, 2) - p
    dist2 = np.einsum("ij,ij->i", ends, ends)
    # A missing critical direction merges an arc with an edge piece (or two edge pieces);
    # an extra one only splits an interval. So keep an endpoint exactly on the circle
    # (rounding can put it just outside r and its crossing root just outside [0, 1]),
    # and one however close to the robot: its direction is exact (the subtraction is),
    # and the rays beside it still meet its edges.
    ends = ends[(dist2 < r * r * (1.0 + 1e-9)) & (dist2 > 0.0)]
    crit = np.concatenate([np.arctan2(ends[:, 1], ends[:, 0]), _circle_crossings(p, r, edges), [-math.pi]])
    crit = np.sort(np.mod(crit + math.pi, 2.0 * math.pi) - math.pi)  # wrap into [-pi, pi)
    crit = crit[np.concatenate([[True], np.diff(crit) > _ANGLE_MERGE])]
    lo = crit
    hi = np.concatenate([crit[1:], [crit[0] + 2.0 * math.pi]])
    width = hi - lo
    keep = width > _ANGLE_MERGE
    lo, hi = lo[keep], hi[keep]
    mid = 0.5 * (lo + hi)
    dirs = np.stack([np.cos(mid), np.sin(mid)], axis=1)
    t, idx = _ray_hits(p, dirs, edges)

    # A robot standing on an edge or corner: rays that start into an obstacle see nothing.
    on_edge = np.zeros(len(mid), dtype=bool)
    if np.min(np.einsum("ij,ij->i", near, near)) < (1e3 * _PROBE * max(r, 1.0)) ** 2:
        reach = _PROBE * max(r, 1.0)
        probe = p + reach * dirs
        # A ray that meets an edge before the probe starts into free space (the robot is
        # just off that edge), even though the probe lands beyond the edge.
        on_edge = ~np.asarray(shapely.intersects_xy(world.free, probe[:, 0], probe[:, 1]), dtype=bool) & (t > reach)

    # Each interval contributes points at angles lo..hi: one (the robot itself) if it
    # starts into an obstacle, two (the ends of its edge piece) if an edge bounds it,
    # or an arc sampled at most ARC_STEP apart. A hit within _TANGENT of r counts as
    # nothing in range: an edge that close to tangent may have no crossings found (the
    # discriminant rounds to <= 0), and clipping its two ends to r would cut a chord
    # across the whole interval.
    arc = ~on_edge & (t >= r * (1.0 - _TANGENT))
    count = np.where(on_edge, 1, np.where(arc, np.ceil((hi - lo) / ARC_STEP).astype(int) + 1, 2))
    owner = np.repeat(np.arange(len(mid)), count)
    j = np.arange(len(owner)) - np.repeat(np.cumsum(count) - count, count)
    theta = lo[owner] + (hi - lo)[owner] * j / np.maximum(count[owner] - 1, 1)
    ray = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    e = edges[np.maximum(idx[owner], 0)]
    d = e[:, 1] - e[:, 0]
    w = e[:, 0] - p
    den = ray[:, 0] * d[:, 1] - ray[:, 1] * d[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        along = (w[:, 0] * d[:, 1] - w[:, 1] * d[:, 0]) / den
    along = np.where(np.abs(den) > 1e-15, along, t[owner])
    radius = np.where(on_edge[owner], 0.0, np.where(arc[owner], r, np.clip(along, 0.0, r)))
    poly = p + radius[:, None] * ray
    # A bounding ray nearly parallel to its edge meets the edge's line a rounding error
    # beyond the vertex it was aimed at, and the ring then folds back along the next
    # edge (an invalid polygon). Clamp points on an edge piece onto the segment.
    piece = ~on_edge[owner] & ~arc[owner] & (along < r)
    dd = np.einsum("ij,ij->i", d, d)
    v = np.clip(np.einsum("ij,ij->i", poly - e[:, 0], d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    poly = np.where(piece[:, None], e[:, 0] + v[:, None] * d, poly)
    # Drop consecutive duplicates (shared interval endpoints).
    step = np.diff(np.concatenate([poly, poly[:1]]), axis=0)
    poly = poly[np.einsum("ij,ij->i", step, step) > 1e-24]
    return poly


def union_area(polygons: Sequence[np.ndarray | Polygon]) -> float:
    """Area of the union of polygons (vertex arrays or shapely), square metres."""
    geoms = [g if isinstance(g, Polygon) else as_polygon(g) for g in polygons]
    geoms = [g if g.is_valid else shapely.make_valid(g) for g in geoms if not g.is_empty]
    if not geoms:
        return 0.0
    return float(shapely.union_all(geoms).area)


def coverage(polygons: Sequence[np.ndarray | Polygon], free_area: float) -> float:
    """Eq. (10)-(12): J = area(union of monitored sets) / area(free space)."""
    return union_area(polygons) / free_area
