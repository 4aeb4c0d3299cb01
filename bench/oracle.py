"""An offline, full-knowledge reference for coverage quality: not a controller.

The oracle holds the map (a :class:`World`) and evaluates the exact noiseless J
as often as it likes. Each restart places the robots greedily on a lattice of
admissible points (restart 0: largest range first, each robot where it adds the
most covered area; later restarts: a random order, each robot at one of the
``top`` best points, drawn from ``swarm.domain.rng.stream(seed, "oracle", step=k)``),
then improves the placement by

* relocation: each robot in turn is lifted and put back at the lattice point
  where it adds the most area given the others (a jump out of a local optimum);
* pattern search: each robot in turn tries eight moves (axes and diagonals) of
  length h and takes the best that raises J; h halves when no robot improves.

Every restart is searched coarsely (h down to ``coarse_step``); the ``polish``
best, and every configuration passed in ``seeds`` (e.g. an on-line method's
final positions), are then searched down to ``min_step``. Moves are only ever
accepted when they raise J, so the oracle is never worse than an admissible
seed. Visibility polygons are cached per (position, range).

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
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from swarm.app.sim import true_coverage
from swarm.domain.geometry import World, as_polygon, visibility_polygon
from swarm.domain.rng import stream

__all__ = ["OracleResult", "admissible", "lattice", "oracle", "upper_bound"]

_GAIN = 1e-9  # J gains below this are rounding, not progress (stops the search cycling)
_D = math.sqrt(0.5)
_MOVES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [_D, _D], [-_D, _D], [_D, -_D], [-_D, -_D]])


@dataclass(frozen=True)
class OracleResult:
    positions: np.ndarray  # (M, 2) metres, in the team order of ``ranges``
    J: float  # exact noiseless J of ``positions``
    upper_bound: float  # min(1, sum(pi r_i^2) / free area)
    restarts: int
    evaluations: int  # visibility polygons computed, lattice included
    wall_s: float
    source: str = ""  # where the winner came from: "restart <k>" or "seed <k>"
    seed_J: tuple[float, ...] = ()  # exact J of each configuration passed in ``seeds`` (nan if inadmissible)

    @property
    def gap(self) -> float:
        """upper_bound - J: how far the oracle is from the trivial bound (not from the optimum)."""
        return self.upper_bound - self.J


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
    """Exact-J evaluations for one world and team, counted, with visibility polygons cached."""

    def __init__(self, world: World, ranges: np.ndarray, radius: float, pts: np.ndarray, polys: dict[float, np.ndarray]) -> None:
        self.world = world
        self.ranges = ranges
        self.radius = radius
        self.pts = pts
        self.polys = polys
        self.cand_area = {r: shapely.area(p) for r, p in polys.items()}
        self.evaluations = 0
        self.cache: dict[tuple[float, float, float], Polygon] = {}

    def poly(self, p: np.ndarray, r: float) -> Polygon:
        key = (float(p[0]), float(p[1]), float(r))
        g = self.cache.get(key)
        if g is None:
            self.evaluations += 1
            g = as_polygon(visibility_polygon(self.world, p, r))
            g = g if g.is_valid else shapely.make_valid(g)
            self.cache[key] = g
        return g

    def separated(self, p: np.ndarray, others: np.ndarray) -> bool:
        return len(others) == 0 or bool(np.min(np.hypot(*(others - p).T)) >= 2.0 * self.radius)

    def _best(self, r: float, covered: shapely.Geometry, ok: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The k admissible lattice points (range r) adding most area to ``covered``, best first, and their gains.

        Gain = area(g) - area(g & covered) <= area(g): candidates are scanned in
        falling area(g) order and the scan stops once k gains at least as large
        as every unscanned area(g) are known, so the answer is exact.
        """
        cand = self.polys[r]
        area = self.cand_area[r]
        idx = np.flatnonzero(ok)
        idx = idx[np.argsort(-area[idx], kind="stable")]
        if covered.is_empty:
            return idx[:k], area[idx[:k]]
        shapely.prepare(covered)
        got_i: list[np.ndarray] = []
        got_g: list[np.ndarray] = []
        chunk = 48
        for start in range(0, len(idx), chunk):
            part = idx[start : start + chunk]
            gain = area[part].copy()
            hit = shapely.intersects(covered, cand[part])
            if np.any(hit):
                gain[hit] -= shapely.area(shapely.intersection(cand[part[hit]], covered))
            got_i.append(part)
            got_g.append(gain)
            allg = np.concatenate(got_g)
            nxt = start + chunk
            if nxt < len(idx) and len(allg) >= k and np.sort(allg)[-k] >= area[idx[nxt]]:
                break
        alli, allg = np.concatenate(got_i), np.concatenate(got_g)
        order = np.argsort(-allg, kind="stable")[:k]
        return alli[order], allg[order]

    def _free_of(self, x: np.ndarray, placed: list[int]) -> np.ndarray:
        ok = np.ones(len(self.pts), dtype=bool)
        for j in placed:
            ok &= np.hypot(*(self.pts - x[j]).T) >= 2.0 * self.radius
        return ok

    def greedy(self, order: np.ndarray, rng: np.random.Generator | None, top: int) -> tuple[np.ndarray, list[Polygon]]:
        """Place robots in ``order``, each at the lattice point adding the most area (or one of the ``top`` best)."""
        M = len(self.ranges)
        x = np.zeros((M, 2))
        placed: list[int] = []
        covered: shapely.Geometry = Polygon()
        P: list[Polygon] = [Polygon()] * M
        for i in order:
            r = float(self.ranges[i])
            ok = self._free_of(x, placed)
            ranked, _ = self._best(r, covered, ok, 1 if rng is None else top)
            k = int(ranked[0]) if rng is None else int(ranked[rng.integers(0, len(ranked))])
            x[i], P[i] = self.pts[k], self.polys[r][k]
            covered = shapely.union(covered, P[i])
            placed.append(int(i))
        return x, P

    def relocate(self, x: np.ndarray, P: list[Polygon]) -> bool:
        """Lift each robot in turn and put it at the lattice point adding most area, if that raises J."""
        moved = False
        M = len(x)
        for i in range(M):
            r = float(self.ranges[i])
            others = shapely.union_all([P[j] for j in range(M) if j != i])
            here = P[i].area - (shapely.intersection(P[i], others).area if not others.is_empty else 0.0)
            ok = self._free_of(x, [j for j in range(M) if j != i])
            best, gain = self._best(r, others, ok, 1)
            k = int(best[0])
            if (gain[0] - here) / self.world.area > _GAIN:
                x[i], P[i] = self.pts[k], self.polys[r][k]
                moved = True
        return moved

    def pattern(self, x: np.ndarray, P: list[Polygon], *, step: float, min_step: float) -> None:
        """Eight moves of length h per robot, best improving move first; h halves on no progress."""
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

    def improve(self, x: np.ndarray, P: list[Polygon], *, step: float, min_step: float, rounds: int = 4) -> tuple[np.ndarray, list[Polygon]]:
        """Relocation then pattern search, repeated while relocation still finds a better spot."""
        x, P = x.copy(), list(P)
        for _ in range(rounds):
            moved = self.relocate(x, P)
            self.pattern(x, P, step=step, min_step=min_step)
            if not moved:
                break
        return x, P


def oracle(
    world: World,
    ranges: np.ndarray,
    radius: float,
    *,
    seed: int = 0,
    restarts: int = 16,
    points: int = 900,
    top: int = 4,
    coarse_step: float = 0.1,
    min_step: float = 0.01,
    polish: int = 3,
    seeds: Sequence[np.ndarray] = (),
) -> OracleResult:
    """The best admissible configuration found for a team with sensing ranges ``ranges`` ((M,) metres).

    restarts: greedy placements searched (restart 0 deterministic, the others
    from ``stream(seed, "oracle", step=k)``); points: lattice size; top: random
    restarts pick among this many best lattice points; coarse_step / min_step:
    where the pattern search stops for every restart / for the ``polish`` best
    and the ``seeds``. seeds: (M, 2) configurations in metres, team order, also
    polished (inadmissible ones are skipped; their J is reported as nan).
    """
    t0 = time.perf_counter()
    ranges = np.asarray(ranges, dtype=float)
    pts = lattice(world, radius, points=points)
    if len(pts) < len(ranges):
        raise ValueError(f"only {len(pts)} admissible lattice points for {len(ranges)} robots; raise points")
    spacing = math.sqrt(world.area / points)
    polys: dict[float, np.ndarray] = {}
    search = _Search(world, ranges, radius, pts, polys)
    for r in sorted(set(ranges.tolist())):
        polys[r] = np.array([search.poly(p, r) for p in pts], dtype=object)
    search.cand_area = {r: shapely.area(p) for r, p in polys.items()}

    def area(P: list[Polygon]) -> float:
        return float(shapely.union_all(P).area)

    found: list[tuple[float, int, np.ndarray, list[Polygon]]] = []
    for restart in range(restarts):
        if restart == 0:
            order, rng = np.argsort(-ranges, kind="stable"), None
        else:
            rng = stream(seed, "oracle", step=restart)
            order = rng.permutation(len(ranges))
        x, P = search.greedy(order, rng, top)
        x, P = search.improve(x, P, step=spacing, min_step=coarse_step)
        found.append((area(P), restart, x, P))
    found.sort(key=lambda f: (-f[0], f[1]))

    finals: list[tuple[float, str, np.ndarray]] = []
    for _, restart, x, P in found[:polish]:
        x, P = search.improve(x, P, step=coarse_step, min_step=min_step)
        finals.append((true_coverage(world, x, ranges), f"restart {restart}", x))
    seed_J: list[float] = []
    for k, s in enumerate(seeds):
        x0 = np.array(s, dtype=float).reshape(len(ranges), 2)
        if not admissible(world, x0, radius):
            seed_J.append(float("nan"))
            continue
        J0 = true_coverage(world, x0, ranges)
        seed_J.append(J0)
        finals.append((J0, f"seed {k} (as given)", x0))
        P0 = [search.poly(p, float(r)) for p, r in zip(x0, ranges)]
        x, P = search.improve(x0, P0, step=spacing, min_step=min_step)
        finals.append((true_coverage(world, x, ranges), f"seed {k}", x))
    best_J, best_src, best_x = max(finals, key=lambda f: f[0])
    if not admissible(world, best_x, radius):  # a bug, not a user error
        raise RuntimeError(f"oracle produced an inadmissible configuration ({best_src})")
    return OracleResult(
        positions=best_x,
        J=best_J,
        upper_bound=upper_bound(ranges, world.area),
        restarts=restarts,
        evaluations=search.evaluations,
        wall_s=time.perf_counter() - t0,
        source=best_src,
        seed_J=tuple(seed_J),
    )
