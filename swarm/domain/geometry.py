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
``(ARC_STEP)**2 / 6`` (5e-5 at the default). The sweep is compiled C
(``_kernels.c``, built at install), whose comments give its tolerances.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from swarm.domain._kernels import union_area as _union_area
from swarm.domain._kernels import visibility as _visibility

__all__ = [
    "ARC_STEP",
    "World",
    "visibility_polygon",
    "own_share",
    "coverage",
    "union_area",
    "as_polygon",
]

#: Largest angle (radians) between consecutive points sampled on the range circle.
ARC_STEP = 2.0 * math.pi / 360.0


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
        object.__setattr__(self, "edges", np.ascontiguousarray(edges, dtype=float))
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


def visibility_polygon(world: World, position: Sequence[float] | np.ndarray, r: float) -> np.ndarray:
    """The range-limited visibility polygon of ``position`` in ``world``.

    position: (2,) metres; r: sensing range, metres.
    Returns an ``(n, 2)`` float array of vertices, counter-clockwise, of the
    set of points q with |q - p| < r whose segment to p lies in free space.
    A position outside free space sees nothing (an empty ``(0, 2)`` array).

    The sweep itself is compiled (``_kernels.c``: about 30 us for 80 edges in
    range against 0.2-0.5 ms for the numpy version it replaced); shapely's robust
    predicate decides whether the position is in free space at all.
    """
    p = np.asarray(position, dtype=float)
    if not world.contains(p[None])[0]:
        return np.empty((0, 2))
    out = _visibility(world.edges, float(p[0]), float(p[1]), float(r), ARC_STEP)
    return np.frombuffer(bytearray(out), dtype=float).reshape(-1, 2)


def union_area(polygons: Sequence[np.ndarray | Polygon], centres: np.ndarray | Sequence[Sequence[float]] | None = None) -> float:
    """Area of the union of polygons (vertex arrays or shapely), square metres.

    Vertex arrays go to the compiled kernel (``_kernels.c``: Green's theorem over
    the pieces of edges no other polygon covers; 4-5x shapely's union at 64
    robots), which agrees with shapely to rounding on simple polygons. A polygon
    that crosses itself, a coordinate that is not finite, or a shapely input
    takes shapely's path (``make_valid``, then the union).

    centres: optional ``(M, 2)`` metres, one point per polygon about which it is
    star-shaped if it came from a sensor (each robot's reported position). It
    only spares the kernel the test that a polygon does not cross itself; the
    area does not depend on it.
    """
    if all(isinstance(g, np.ndarray) for g in polygons):
        rings = [np.ascontiguousarray(g, dtype=float).reshape(-1, 2) for g in polygons]
        offsets = np.zeros(len(rings) + 1, dtype=np.int64)
        np.cumsum([len(r) for r in rings], out=offsets[1:])
        packed = np.concatenate(rings) if rings else np.empty((0, 2))
        if centres is None:
            area = _union_area(packed, offsets)
        else:
            area = _union_area(packed, offsets, np.ascontiguousarray(centres, dtype=float).reshape(len(rings), 2))
        if area >= 0.0:
            return area
    geoms = [g if isinstance(g, Polygon) else as_polygon(g) for g in polygons]
    geoms = [g if g.is_valid else shapely.make_valid(g) for g in geoms if not g.is_empty]
    if not geoms:
        return 0.0
    return float(shapely.union_all(geoms).area)


def own_share(
    own: np.ndarray,
    others: Sequence[np.ndarray],
    centre: Sequence[float] | None = None,
    centres: np.ndarray | Sequence[Sequence[float]] | None = None,
) -> float:
    """Area of ``own`` that none of ``others`` covers, square metres (vertex arrays, metres).

    Only the polygons whose bounding boxes meet ``own``'s take part (the others
    cannot change it): the area of their union with ``own`` less that of their
    union alone (:func:`union_area`). This is what one robot adds to the team's
    union. centre and centres: the robots' reported positions, as for
    :func:`union_area` (own's, then the others' in their order).
    """
    own = np.ascontiguousarray(own, dtype=float).reshape(-1, 2)
    if len(own) < 3:
        return 0.0
    x0, y0 = own.min(axis=0)
    x1, y1 = own.max(axis=0)
    near = [
        i
        for i, o in enumerate(others)
        if len(o) >= 3 and o[:, 0].min() <= x1 and o[:, 0].max() >= x0 and o[:, 1].min() <= y1 and o[:, 1].max() >= y0
    ]
    if centre is None or centres is None:
        share = union_area([own, *(others[i] for i in near)]) - union_area([others[i] for i in near])
    else:
        c = np.asarray(centres, dtype=float).reshape(-1, 2)
        share = union_area([own, *(others[i] for i in near)], [centre, *c[near]]) - union_area([others[i] for i in near], c[near])
    return max(share, 0.0)  # a difference of two areas: a covered polygon can come out a rounding below 0


def coverage(
    polygons: Sequence[np.ndarray | Polygon], free_area: float, centres: np.ndarray | Sequence[Sequence[float]] | None = None
) -> float:
    """Eq. (10)-(12): J = area(union of monitored sets) / area(free space); centres as for :func:`union_area`."""
    return union_area(polygons, centres) / free_area
