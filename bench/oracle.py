"""An offline, full-knowledge reference for coverage quality: not a controller.

The oracle holds the map (a :class:`World`) and evaluates the exact noiseless J
as often as it likes. It places the robots greedily, largest range first, on a
lattice of free points (each robot where it adds the most covered area), then
improves the placement by local search: each robot in turn tries the four
coordinate moves of length h and takes the best that raises J; h halves when
no robot can improve, down to ``min_step``. Restarts (seeded) place the robots
in a random order, each at one of the ``top`` best lattice points, and the
best final configuration wins.

A configuration is admissible when every robot is in free space at least
``radius`` from any wall or obstacle and no two robots are closer than
``2 * radius``. Robots are placed anywhere in free space, whether or not a
controller could drive them there, so the oracle's J is a target to compare
with, not a bound: a controller may beat it. The reported J is recomputed from
scratch on the returned configuration (:func:`swarm.app.sim.true_coverage`).
:func:`upper_bound` is the trivial bound min(1, sum(pi r_i^2) / free area).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from swarm.domain.geometry import World, as_polygon, visibility_polygon
from swarm.app.sim import true_coverage

__all__ = ["OracleResult", "oracle", "upper_bound", "admissible", "lattice"]

_GAIN = 1e-9  # J gains below this are rounding, not progress (stops the search cycling)
_MOVES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


@dataclass(frozen=True)
class OracleResult:
    positions: np.ndarray  # (M, 2) metres, in the team order of ``ranges``
    J: float  # exact noiseless J of ``positions``
    upper_bound: float  # min(1, sum(pi r_i^2) / free area)
    restarts: int
    evaluations: int  # visibility polygons computed, lattice included
    wall_s: float


def upper_bound(ranges: np.ndarray, free_area: float) -> float:
    """min(1, sum(pi r_i^2) / free_area): no team covers more than its disks' total area."""
    return min(1.0, float(np.sum(np.pi * np.asarray(ranges, dtype=float) ** 2)) / free_area)


def admissible(world: World, positions: np.ndarray, radius: float) -> bool:
    """Every robot in free space with clearance >= radius, pairwise distance >= 2 * radius."""
    x = np.asarray(positions, dtype=float)
    if not np.all(world.contains(x)):
        return False
    if any(world.clearance(p) < radius for p in x):
        return False
    d = np.hypot(*(x[:, None, :] - x[None, :, :]).transpose(2, 0, 1))
    return bool(np.all(d[np.triu_indices(len(x), k=1)] >= 2.0 * radius))


def _clear(world: World, points: np.ndarray, radius: float) -> np.ndarray:
    """(n,) bool: in free space with clearance >= radius (vectorised :meth:`World.clearance`)."""
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    inside = world.contains(points)
    dist = shapely.distance(world.free.boundary, shapely.points(points))
    return inside & (dist >= radius)


def lattice(world: World, radius: float, *, points: int) -> np.ndarray:
    """About ``points`` free points ((n, 2) metres) on a square grid over the free space."""
    xmin, ymin, xmax, ymax = world.free.bounds
    h = math.sqrt(world.area / points)
    xs = np.arange(xmin + h / 2, xmax, h)
    ys = np.arange(ymin + h / 2, ymax, h)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    return grid[_clear(world, grid, radius)]


class _Search:
    """Exact-J evaluations for one world and team, counted."""

    def __init__(self, world: World, ranges: np.ndarray, radius: float) -> None:
        self.world = world
        self.ranges = ranges
        self.radius = radius
        self.evaluations = 0

    def poly(self, p: np.ndarray, r: float) -> Polygon:
        self.evaluations += 1
        g = as_polygon(visibility_polygon(self.world, p, r))
        return g if g.is_valid else shapely.make_valid(g)

    def separated(self, p: np.ndarray, others: np.ndarray) -> bool:
        return len(others) == 0 or bool(np.min(np.hypot(*(others - p).T)) >= 2.0 * self.radius)

    def greedy(self, pts: np.ndarray, polys: dict[float, np.ndarray], order: np.ndarray, rng: np.random.Generator | None, top: int) -> tuple[np.ndarray, list[Polygon]]:
        """Place robots in ``order``, each at the lattice point adding the most area."""
        M = len(self.ranges)
        x = np.zeros((M, 2))
        placed: list[int] = []
        covered: shapely.Geometry = Polygon()
        P: list[Polygon] = [Polygon()] * M
        for i in order:
            cand = polys[float(self.ranges[i])]
            d_ok = np.ones(len(pts), dtype=bool)
            for j in placed:
                d_ok &= np.hypot(*(pts - x[j]).T) >= 2.0 * self.radius
            area = shapely.area(shapely.union(cand, covered))
            area = np.where(d_ok, area, -np.inf)
            ranked = np.argsort(-area, kind="stable")
            k = int(ranked[0]) if rng is None else int(ranked[rng.integers(0, min(top, int(np.sum(d_ok))))])
            x[i] = pts[k]
            P[i] = cand[k]
            covered = shapely.union(covered, cand[k])
            placed.append(int(i))
        return x, P

    def local(self, x: np.ndarray, P: list[Polygon], *, step: float, min_step: float) -> tuple[np.ndarray, list[Polygon]]:
        """Coordinate moves of length h per robot, best improving move first; h halves on no progress."""
        x, P = x.copy(), list(P)
        M = len(x)
        h = step
        while h >= min_step:
            improved = False
            for i in range(M):
                others = shapely.union_all([P[j] for j in range(M) if j != i])
                here = shapely.union(others, P[i]).area
                cand = x[i] + h * _MOVES
                ok = _clear(self.world, cand, self.radius)
                rest = np.delete(x, i, axis=0)
                best_gain, best_k, best_poly = _GAIN, -1, None
                for k in np.flatnonzero(ok):
                    if not self.separated(cand[k], rest):
                        continue
                    g = self.poly(cand[k], float(self.ranges[i]))
                    gain = (shapely.union(others, g).area - here) / self.world.area
                    if gain > best_gain:
                        best_gain, best_k, best_poly = gain, int(k), g
                if best_poly is not None:
                    x[i], P[i] = cand[best_k], best_poly
                    improved = True
            if not improved:
                h /= 2.0
        return x, P


def oracle(
    world: World,
    ranges: np.ndarray,
    radius: float,
    *,
    seed: int = 0,
    restarts: int = 4,
    points: int = 900,
    top: int = 4,
    min_step: float = 0.02,
) -> OracleResult:
    """The best admissible configuration found for a team with sensing ranges ``ranges`` ((M,) metres).

    Restart 0 is the plain greedy placement (largest range first); restarts
    1..restarts-1 draw a random order and pick among the ``top`` best lattice
    points, from ``np.random.default_rng([seed, restart])``. Local search
    starts with steps of one lattice spacing and stops below ``min_step`` metres.
    """
    t0 = time.perf_counter()
    ranges = np.asarray(ranges, dtype=float)
    search = _Search(world, ranges, radius)
    pts = lattice(world, radius, points=points)
    if len(pts) < len(ranges):
        raise ValueError(f"only {len(pts)} admissible lattice points for {len(ranges)} robots; raise points")
    spacing = math.sqrt(world.area / points)
    polys = {r: np.array([search.poly(p, r) for p in pts], dtype=object) for r in sorted(set(ranges.tolist()))}
    best_x: np.ndarray | None = None
    best_J = -1.0
    for restart in range(restarts):
        if restart == 0:
            order, rng = np.argsort(-ranges, kind="stable"), None
        else:
            rng = np.random.default_rng([seed, restart])
            order = rng.permutation(len(ranges))
        x, P = search.greedy(pts, polys, order, rng, top)
        x, P = search.local(x, P, step=spacing, min_step=min_step)
        J = true_coverage(world, x, ranges)
        if J > best_J:
            best_x, best_J = x, J
    assert best_x is not None and admissible(world, best_x, radius)
    return OracleResult(
        positions=best_x,
        J=true_coverage(world, best_x, ranges),
        upper_bound=upper_bound(ranges, world.area),
        restarts=restarts,
        evaluations=search.evaluations,
        wall_s=time.perf_counter() - t0,
    )
