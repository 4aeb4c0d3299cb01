"""A map-free explore-then-place coverage controller.

The controller never sees the obstacle map. It learns one from what the robots
report: every step, each robot's visibility polygon P_i (reported at its
reported pose x_i) is rasterised onto a grid of cells of side h over the
mission's bounding box:

* a cell is *seen* once its centre has fallen inside some P_i;
* a cell is *wall* once a wall edge of some P_i crossed it. The boundary of a
  range-limited visibility polygon has three kinds of edge: arcs of the range
  circle (both ends at distance ~ r_i from x_i, and short: the sensor samples
  the arc 1 degree apart, so an edge spanning more than 3 degrees seen from x_i
  is a wall near the range limit), shadow edges (collinear with x_i: the view
  continues behind them) and walls (everything else). Only walls are evidence
  of an obstacle; range and pose noise move vertices radially about the robot,
  so shadow edges stay radial, angles do not change, and the tests are exact.

Everything else is *unknown*. The planner values cell c at v_c = 1 if seen,
1/2 if wall (a wall cell is partly free), w if unknown and *live*, 0 otherwise.
A live unknown cell is connected to seen free space through non-wall cells,
through no gap narrower than 3 cells (a corner of the walls not yet seen is no
door), and not *dead* (dead: the learned map says a robot sees it from where it
stood at some step, within r_i - 2h, yet its polygon did not cover it). The
optimism weight is

    w = 1                                   while A - area(seen) > 1% of A,
    w = clip((A - area(seen)) / area(live), 0, 1)   after that,

with A the mission's free area: while much is unseen, unknown space counts as
free (that is what drives exploration); once the seen area is close to A the
unknown cells left are mostly obstacle, and lose their value.

Planning (at the first step, then every ``replan`` = 8 steps if the map grew by
more than 0.2% of A, every 32 steps on any change, once when every robot has
arrived, and every 16 steps while nothing changes, every 8 during the sweep):

1. Traversable cells: seen, at least radius + margin (0.1 m + 3 pose-noise
   std) from *solid* cells and at least radius from unknown cells, connected
   to a robot. A wall cell is solid if more polygons had a wall edge through
   it than held its centre: range noise smears a wall edge over the free cells
   in front of the wall, which would otherwise close the doors.
2. Candidates: about 350 traversable cells on a lattice, plus the robots and
   the old targets. The learned visibility V(p, r) is ray-cast on the grid
   (2 pi r / 0.7h rays sampled every h/2; a ray stops at the edge of the grid
   and after its first wall cell; unknown cells are transparent). With
   ``wall_lines`` (off by default: it made the model right at doors but not J
   better, README) a ray stops in a wall cell only once behind its wall lines
   (:meth:`LearnedMap.blocking`), so rays along a wall or past a door's jamb
   go on. Lattice masks are cached and dropped only when a newly blocking cell
   was visible from them.
2'. The sweep, first: the whole team explores, then it is placed. Each robot
   goes where it newly sees the most live unknown space per metre of travel:
   stand point c is worth U(c) / (d_i(c) + r_i), U the live unknown cells c's
   view covers (a cell a robot chosen before will see counts 1/4), d_i the
   geodesic travel. Robots are chosen best pair first, so the team spreads
   over the frontiers; a robot keeps its stand point while it is still the
   best, goes on when it gets there, and holds if no stand point would show
   it 0.5% of A that nobody has seen. The sweep ends when less than 1% of A is
   unseen or less than 3% of A is live, when it saw less than 1% of A more
   in 24 steps (a team travelling down a corridor to the rooms beyond sees
   1-2%), when no robot has a stand point worth going to, once (from
   10% of the mission on) the team could not reach the placement on what it
   has seen (greedy, below) before 38% of the mission (``sweep_arrive``),
   or at 30% of the mission (``sweep_budget``), whichever comes first. There is no
   refinement during the sweep. Placement (below) takes over from there,
   frontier exploration (5.) included for what is left.
3. Placement: maximise
   J_hat(x) = sum_c v_c [c in U_i V(x_i, r_i)] (cells of h^2; wall cells
   count 1/2), from four starts: greedy (largest range first, each robot at
   the candidate adding most; when the map has not changed since the last
   plan, each robot at one of its 4 best candidates, drawn from the
   ``"explore"`` stream (step), so the search goes on while the team stands)
   together with ``restarts`` = 6 randomised greedy ones drawn from the same
   stream, searched side by side (one matrix product per robot for all of
   them) and the best kept,
   the old targets, the current positions, and the best configuration
   measured so far (J from the reported polygons, in ``observe``). Each is
   improved by coordinate ascent over the candidates (each robot to its best
   candidate given the others) and then pattern moves of 0.4, 0.2, 0.1 m.
   Targets keep ``separation`` + 0.05 m apart.
4. Choice: every start's placement, the old targets and the best measured
   configuration are compared by the coverage they give summed over the steps
   left in the mission, (E + (left - T) * J_hat - c_travel * path) / left, with
   T the geodesic travel time of the slowest robot that travels (a robot off
   the traversable set starts from the nearest traversable cell; the option's
   places matched to the robots as they will be, see the end of this step) and
   E the coverage summed over the journey, robot by robot (``_en_route``): the
   robots staying within 1 m of their place keep their view, each travelling
   robot adds its target's view (known cells) when it arrives, and until then
   sees ``en_route_share`` = 3/4 of its share of what the team sees now (it was
   1/2, and on 52 journeys of the tuning maps the team's mean J on the way was
   higher than that predicted in 47, by 23% at the median; see the README). A
   journey that cannot pay back before the end is not started, and a plan that
   did not pay off is undone. (Counting the team at half its view until the
   slowest robot arrived turned down journeys in which all but one robot arrive
   early: on hall8 of the tuning set the team stood at 0.96 of its oracle from
   step 170 on while the search offered 0.99.) Besides the starts' placements,
   the options include relocations of the current targets (a target whose cell
   is no longer traversable starts from the nearest traversable cell, as do the
   starts): one robot moved to a candidate, or two robots of different ranges
   trading places, the move with the highest ((left - T) * (gain - here) - T *
   here / 2) / left (T the travel in steps from where the robots are, gain what
   the moved robots see there and here what they see at their targets, counting
   only what no other robot sees), then pattern moves of every robot (as for
   the placements), then one more such move on top. On a map completed late the
   search's best placement can need a robot to travel 20 m, which never pays;
   moving one robot does (office1 of the tuning set: 0.86 to 0.90 of 0.90 at
   step 300).
   The choice replaces the old targets only if higher by 1% (no thrashing);
   robots of equal range are then matched to targets by pairwise swaps that
   shorten the summed path, and robots of different ranges swap when that
   shortens the longest journey at a cost of at most 0.5% of the placement's
   value.
5. Frontier exploration: the placement sees only a range past the frontier,
   so a corridor leading to unseen rooms is worth little to it. Each
   4-connected component of live unknown cells worth min(its area, A -
   area(seen)) >= 2% of A that no target's view reaches into (or any, once
   the team has arrived) gets the nearest robot not yet sent (at most half
   the team), which heads for the traversable cell nearest to it within
   radius + 2 cells of the component's frontier, through free cells. An
   explorer that arrives goes on at once to the next frontier point (not
   within 0.75 m of one reached before); one that has not arrived in twice
   the journey's time and 20 steps gives up. Journeys must end within the
   first 40% of the mission (``explore_budget``) and take at most half the
   steps left: then the team is placed.
6. Motion: a navigation function phi_i (8-connected geodesic distance to the
   target over traversable cells, by repeated relaxation) per target. Each step
   robot i moves to the point of rings of radius max_step, max_step/2,
   max_step/4 around x_i (or straight onto the target when within max_step)
   with the smallest phi_i that lies in its current visibility polygon shrunk
   by the radius (``Feasibility.robot_ok``) and keeps ``separation`` from the
   robots already decided (their proposals) and from those not yet decided
   (their current positions), so holding is always a feasible fall-back and
   the whole configuration is checked once more before it is returned.
   A robot blocked by another steps aside (giving up at most 0.3 m of phi);
   one parked within 1.2 m of a robot blocked for 3 steps moves away from it
   (doors); one that made no progress for 10 steps takes a random feasible
   sidestep drawn from the ``"explore"`` stream (robot id, step).
7. Refinement on measured J: once every robot stands at its target, one robot
   per step (in turn) tries a move of up to max_step in a direction drawn from
   the ``"explore"`` stream (robot id, step), the others at the refined
   configuration; the J measured there next step is kept if higher by more
   than the noise allows (0.06 * pose-noise std). A new plan that changes the
   targets starts the refinement afresh.

Nothing else is random, so the same inputs give the same proposals bit for bit.

The map persists across team changes (:meth:`Explorer.for_team`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely

from swarm.domain.feasibility import Feasibility
from swarm.domain.rng import stream
from swarm.domain.scenario import Mission

__all__ = ["Explorer", "LearnedMap"]

_SHADOW_SIN = 1e-6  # |sin| of the angle between an edge and the ray to its end below which it is a shadow edge
_ARC_SLACK = 0.25  # an edge whose ends are both within this of r_i (metres) ...
_ARC_SPAN = math.radians(3.0)  # ... and which spans at most this angle seen from x_i is part of the range arc
_OFF_GRID = 1e4  # metres: navigation value of a point the geodesic field does not reach
_STALLED = 3  # steps without progress after which a robot counts as blocked
_MAKE_WAY = 1.2  # metres: a robot parked this close to a blocked one moves away from it
_STAY = 1.0  # metres: a robot whose target is this near keeps its view while the others travel
_YIELD = 0.3  # metres of progress a blocked robot may give up to step aside
_VISITED = 0.75  # metres: a frontier point this near one reached before is not gone to again
_CORNER = math.cos(math.radians(20.0))  # wall edges of a cell closer in direction than 20 degrees are one wall
_NEIGHBOURS = ((0, 1, 1.0), (1, 0, 1.0), (0, -1, 1.0), (-1, 0, 1.0), (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2)), (-1, 1, math.sqrt(2)), (-1, -1, math.sqrt(2)))


def _shift_or(a: np.ndarray, k: int) -> np.ndarray:
    """Binary dilation of ``a`` ((ny, nx) bool) by a disk of k cells."""
    out = a.copy()
    ny, nx = a.shape
    for dy in range(-k, k + 1):
        for dx in range(-k, k + 1):
            if (dx, dy) == (0, 0) or dx * dx + dy * dy > k * k + k:
                continue
            ys, yd = (slice(0, ny - dy), slice(dy, ny)) if dy >= 0 else (slice(-dy, ny), slice(0, ny + dy))
            xs, xd = (slice(0, nx - dx), slice(dx, nx)) if dx >= 0 else (slice(-dx, nx), slice(0, nx + dx))
            out[yd, xd] |= a[ys, xs]
    return out


class LearnedMap:
    """The explored map: seen and wall cells on a grid over the mission's bounds.

    bounds: (xmin, ymin, xmax, ymax) metres; h: cell side, metres.
    """

    def __init__(self, bounds: tuple[float, float, float, float], h: float) -> None:
        xmin, ymin, xmax, ymax = bounds
        self.h = h
        self.x0, self.y0 = xmin, ymin
        self.nx = max(1, math.ceil((xmax - xmin) / h))
        self.ny = max(1, math.ceil((ymax - ymin) / h))
        self.xc = xmin + (np.arange(self.nx) + 0.5) * h
        self.yc = ymin + (np.arange(self.ny) + 0.5) * h
        self.seen = np.zeros((self.ny, self.nx), dtype=bool)
        self.wall = np.zeros((self.ny, self.nx), dtype=bool)
        # Evidence counts: polygons whose interior held the cell's centre, and polygons with a
        # wall edge through the cell. Noise smears wall edges over neighbouring free cells.
        self.free_hits = np.zeros((self.ny, self.nx), dtype=np.int32)
        self.wall_hits = np.zeros((self.ny, self.nx), dtype=np.int32)
        # The walls inside each wall cell: up to two lines n . q = c of wall edges that crossed
        # it (n the unit normal towards the robot that saw the edge: the free side), the first
        # of each direction (within _CORNER), and a point of the edge (see LearnedMap.blocking).
        self.line = np.zeros((self.ny, self.nx, 2, 5))  # n_x, n_y, c, and a point of the edge
        self.lines = np.zeros((self.ny, self.nx), dtype=np.int8)  # lines kept; 3: more directions than two
        self.version = 0  # bumped whenever a cell changes

    def copy(self) -> LearnedMap:
        other = LearnedMap((self.x0, self.y0, self.x0 + self.nx * self.h, self.y0 + self.ny * self.h), self.h)
        other.seen, other.wall, other.version = self.seen.copy(), self.wall.copy(), self.version
        other.free_hits, other.wall_hits = self.free_hits.copy(), self.wall_hits.copy()
        other.line, other.lines = self.line.copy(), self.lines.copy()
        return other

    def cell(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(iy, ix, inside) of the cells holding ``points`` ((n, 2) metres); clipped indices."""
        ix = np.floor((points[..., 0] - self.x0) / self.h).astype(np.int64)
        iy = np.floor((points[..., 1] - self.y0) / self.h).astype(np.int64)
        inside = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        return np.clip(iy, 0, self.ny - 1), np.clip(ix, 0, self.nx - 1), inside

    def add(self, pose: np.ndarray, polygon: np.ndarray, r: float) -> bool:
        """Rasterise one reported visibility polygon ((n, 2) metres, seen from ``pose``); True if the map changed."""
        poly = np.asarray(polygon, dtype=float)
        if len(poly) < 3:
            return False
        geom = shapely.Polygon(poly)
        if not geom.is_valid:
            geom = shapely.make_valid(geom)
        lo = np.min(poly, axis=0)
        hi = np.max(poly, axis=0)
        i0, i1 = np.searchsorted(self.xc, [lo[0], hi[0]])
        j0, j1 = np.searchsorted(self.yc, [lo[1], hi[1]])
        changed = False
        if i1 > i0 and j1 > j0:
            gx, gy = np.meshgrid(self.xc[i0:i1], self.yc[j0:j1])
            inside = np.asarray(shapely.contains_xy(geom, gx, gy), dtype=bool)
            self.free_hits[j0:j1, i0:i1] += inside
            block = self.seen[j0:j1, i0:i1]
            if np.any(inside & ~block):
                block |= inside
                changed = True
        # Wall edges: neither on the range arc nor radial (shadow edges).
        a, b = poly, np.roll(poly, -1, axis=0)
        ra, rb = a - pose, b - pose
        da, db = np.hypot(ra[:, 0], ra[:, 1]), np.hypot(rb[:, 0], rb[:, 1])
        seg = b - a
        length = np.hypot(seg[:, 0], seg[:, 1])
        cross = np.abs(ra[:, 0] * rb[:, 1] - ra[:, 1] * rb[:, 0])
        radial = cross <= _SHADOW_SIN * np.maximum(length, 1e-12) * np.maximum(np.maximum(da, db), 1e-12)
        # The sensor samples its range arc finely (1 degree apart, geometry.ARC_STEP); a wall
        # near the range limit has both ends near r too, but spans a wider angle.
        span = np.arctan2(cross, ra[:, 0] * rb[:, 0] + ra[:, 1] * rb[:, 1])
        arc = (da >= r - _ARC_SLACK) & (db >= r - _ARC_SLACK) & (span <= _ARC_SPAN)
        walls = ~radial & ~arc & (length > 1e-9)
        if np.any(walls):
            n = np.maximum(2, np.ceil(length[walls] / (0.25 * self.h)).astype(int) + 1)
            owner = np.repeat(np.arange(len(n)), n)
            t = (np.arange(len(owner)) - np.repeat(np.cumsum(n) - n, n)) / (n[owner] - 1)
            pts = a[walls][owner] + t[:, None] * seg[walls][owner]
            # Walls on the bounding box lie on the grid's edge, a rounding error either side.
            lo_b = np.array([self.x0, self.y0])
            hi_b = lo_b + self.h * np.array([self.nx, self.ny])
            pts = np.where((pts < lo_b) & (pts > lo_b - 0.5 * self.h), lo_b, pts)
            pts = np.where((pts >= hi_b) & (pts < hi_b + 0.5 * self.h), hi_b - 1e-9, pts)
            iy, ix, ok = self.cell(pts)
            # Make each edge's chain of cells 4-connected, so no ray slips between diagonal cells.
            same = np.concatenate([[False], owner[1:] == owner[:-1]])
            diag = same & np.concatenate([[False], (iy[1:] != iy[:-1]) & (ix[1:] != ix[:-1])])
            iy = np.concatenate([iy, np.roll(iy, 1)[diag]])
            ix = np.concatenate([ix, ix[diag]])
            ok = np.concatenate([ok, ok[diag] & np.roll(ok, 1)[diag]])
            owner = np.concatenate([owner, owner[diag]])
            iy, ix, owner = iy[ok], ix[ok], owner[ok]
            flat = np.unique(iy * self.nx + ix)
            self.wall_hits.reshape(-1)[flat] += 1
            self._lines(iy * self.nx + ix, pose, a[walls], b[walls], owner)
            if len(iy) and not np.all(self.wall[iy, ix]):
                self.wall[iy, ix] = True
                changed = True
        if changed:
            self.version += 1
        return changed

    def _lines(self, flat: np.ndarray, pose: np.ndarray, a: np.ndarray, b: np.ndarray, owner: np.ndarray) -> None:
        """Record the wall edges a-b (seen from ``pose``) crossing cells ``flat`` (owner: the edge of each)."""
        u = (b - a) / np.hypot(*(b - a).T)[:, None]
        n = np.stack([-u[:, 1], u[:, 0]], axis=1)
        c = np.sum(n * a, axis=1)
        flip = np.sum(n * pose, axis=1) < c  # the normal points to the free side, where the robot is
        n[flip], c[flip] = -n[flip], -c[flip]
        edge = np.column_stack([n, c, 0.5 * (a + b)])
        line, lines = self.line.reshape(-1, 2, 5), self.lines.reshape(-1)
        # Most crossings repeat a wall a cell already has; the few left are taken one by one.
        have = lines[flat]
        known = ((have >= 1) & (np.sum(line[flat, 0, :2] * n[owner], axis=1) > _CORNER)) | ((have >= 2) & (np.sum(line[flat, 1, :2] * n[owner], axis=1) > _CORNER))
        todo = ~known & (have < 3)
        for e, cell in zip(owner[todo].tolist(), flat[todo].tolist()):
            k = int(lines[cell])
            if k >= 3 or any(float(line[cell, j, :2] @ n[e]) > _CORNER for j in range(k)):
                continue  # a direction already kept (the same wall, seen again or with noise)
            if k == 2:
                lines[cell] = 3
                continue
            line[cell, k] = edge[e]
            lines[cell] = k + 1

    def blocking(self) -> np.ndarray:
        """(ny, nx) int8: what a wall cell does to a ray passing it.

        0 open (not a wall cell); 1 a ray stops once behind the cell's wall line;
        2 the cell's two walls meet in an obstacle's corner (an edge lies behind
        the other's line, as at a door's jamb, or the two faces of a thin wall):
        a ray stops once behind both; 3 they meet in a room's corner: a ray stops
        behind either; 4 a ray stops in the cell (walls in more directions than two,
        or a wall cell without a line).
        """
        k = self.lines
        one, two = self.line[..., 0, :], self.line[..., 1, :]
        inside = (np.sum(two[..., :2] * one[..., 3:], axis=-1) < two[..., 2]) | (np.sum(one[..., :2] * two[..., 3:], axis=-1) < one[..., 2])
        kind = np.select([k == 1, (k == 2) & inside, k == 2], [1, 2, 3], 4)
        return np.where(self.wall, kind, 0).astype(np.int8)

    @property
    def seen_area(self) -> float:
        return float(np.count_nonzero(self.seen & ~self.wall)) * self.h * self.h

    def solid(self) -> np.ndarray:
        """Wall cells more often crossed by a wall edge than seen through: where obstacles are.

        A wall edge measured with range noise crosses the free cells in front of the
        wall too; those are seen through more often than crossed.
        """
        return self.wall & (self.wall_hits > self.free_hits)

    def unknown(self) -> np.ndarray:
        return ~self.seen & ~self.wall


class _Rays:
    """Ray-cast visibility on the learned map for one range r (metres).

    Rays are sampled every h/2 along 2 pi r / (0.7 h) directions; a ray stops at
    its first blocking cell or at the edge of the grid. From a cell centre the
    cells a ray passes are fixed integer offsets, precomputed once.
    """

    def __init__(self, r: float, h: float) -> None:
        n_rays = max(16, math.ceil(2.0 * math.pi * r / (0.7 * h)))
        ds = 0.5 * h
        d = (np.arange(math.ceil(r / ds)) + 0.5) * ds
        d = d[d < r]
        th = np.linspace(0.0, 2.0 * math.pi, n_rays, endpoint=False)
        self.offsets = d[None, :, None] * np.stack([np.cos(th), np.sin(th)], axis=1)[:, None, :]  # (R, S, 2) metres
        cells = np.floor(0.5 + self.offsets / h).astype(np.int64)
        self.dx, self.dy = cells[..., 0], cells[..., 1]  # (R, S)
        self.r = r

    def _rows(self, grid: LearnedMap, block: np.ndarray, iy: np.ndarray, ix: np.ndarray, inside: np.ndarray, out: np.ndarray, c0: int, origin: np.ndarray) -> None:
        S = iy.shape[-1]
        flat = iy * grid.nx + ix
        kind = block.reshape(-1)[flat]
        stop = (kind == 4) | ~inside
        # In a wall cell with lines (block 1-3), a ray stops at the first sample behind its
        # wall (LearnedMap.blocking), or behind the wall of the cell before it (the sample may
        # already be past the row of wall cells); one grazing the wall goes on.
        lined = (kind >= 1) & (kind <= 3)
        if lined.any():
            line = grid.line.reshape(-1, 2, 5)
            after = np.zeros_like(lined)
            after[..., 1:] = lined[..., :-1]
            for where, back in ((lined, 0), (after, 1)):
                c, rr, k = np.nonzero(where & ~stop)
                cell = flat[c, rr, k - back]
                q = line[cell]  # (n, 2, 5)
                pts = origin[c] + self.offsets[rr, k]
                behind = np.sum(q[:, :, :2] * pts[:, None, :], axis=2) < q[:, :, 2]  # (n, 2)
                how = kind[c, rr, k - back]
                stop[c, rr, k] |= np.where(how == 1, behind[:, 0], np.where(how == 2, behind[:, 0] & behind[:, 1], behind[:, 0] | behind[:, 1]))
        hit = stop.any(axis=2)
        first = np.argmax(stop, axis=2)
        # A ray sees up to and including the wall cell it stops in (partly free), nothing off the grid.
        at_wall = np.take_along_axis(inside & (kind > 0), first[..., None], axis=2)[..., 0]
        last = np.where(hit, first + at_wall, S)
        valid = np.arange(S)[None, None, :] < last[..., None]
        rows = np.broadcast_to(np.arange(c0, c0 + len(iy))[:, None, None], flat.shape)
        out[rows[valid], flat[valid]] = True

    def masks(self, grid: LearnedMap, block: np.ndarray, points: np.ndarray, *, chunk: int = 48) -> np.ndarray:
        """(C, ny*nx) bool: cells each of ``points`` ((C, 2) metres) sees on the learned map."""
        out = np.zeros((len(points), grid.nx * grid.ny), dtype=bool)
        for c0 in range(0, len(points), chunk):
            p = points[c0 : c0 + chunk]
            iy, ix, inside = grid.cell(p[:, None, None, :] + self.offsets[None])
            self._rows(grid, block, iy, ix, inside, out, c0, p)
        return out

    def cell_masks(self, grid: LearnedMap, block: np.ndarray, cells: np.ndarray, *, chunk: int = 64) -> np.ndarray:
        """(C, ny*nx) bool: cells seen from the centres of ``cells`` ((C, 2) int: iy, ix)."""
        out = np.zeros((len(cells), grid.nx * grid.ny), dtype=bool)
        for c0 in range(0, len(cells), chunk):
            c = cells[c0 : c0 + chunk]
            iy = c[:, 0, None, None] + self.dy[None]
            ix = c[:, 1, None, None] + self.dx[None]
            inside = (ix >= 0) & (ix < grid.nx) & (iy >= 0) & (iy < grid.ny)
            origin = np.stack([grid.xc[c[:, 1]], grid.yc[c[:, 0]]], axis=1)
            self._rows(grid, block, np.clip(iy, 0, grid.ny - 1), np.clip(ix, 0, grid.nx - 1), inside, out, c0, origin)
        return out


def _geodesic(trav: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """8-connected distance (cells) from ``goal`` (iy, ix) over ``trav`` ((ny, nx) bool); inf where unreachable."""
    ny, nx = trav.shape
    D = np.full((ny + 2, nx + 2), np.inf)
    core = D[1:-1, 1:-1]
    core[goal] = 0.0
    blocked = ~trav.copy()
    blocked[goal] = False
    for _ in range(4 * (nx + ny) + 10):
        best = core.copy()
        for dy, dx, cost in _NEIGHBOURS:
            np.minimum(best, D[1 + dy : ny + 1 + dy, 1 + dx : nx + 1 + dx] + cost, out=best)
        best[blocked] = np.inf
        if np.array_equal(best, core):
            break
        core[...] = best
    return core.copy()


class Explorer:
    """Map-free explore-then-place controller (see the module docstring).

    Keyword options: ``max_step`` (metres per step, default the mission's
    ``max_step`` or 0.25), ``replan`` (steps between plans while the map grows).
    """

    name = "explore"

    def __init__(self, mission: Mission, *, max_step: float | None = None, replan: int = 8, grid: LearnedMap | None = None) -> None:
        self.mission = mission
        self.ids = tuple(r.id for r in mission.robots)
        self.ranges = np.array([r.range for r in mission.robots], dtype=float)
        self.max_step = float(getattr(mission, "max_step", 0.25) if max_step is None else max_step)
        self.replan = replan
        xmin, ymin, xmax, ymax = mission.bounds
        h = max(0.2, math.sqrt((xmax - xmin) * (ymax - ymin) / 12000.0))
        self.map = grid.copy() if grid is not None else LearnedMap(mission.bounds, h)
        self.margin = 0.1 + 3.0 * mission.pose_noise  # metres kept from seen walls beyond the body radius
        self._rays = {float(r): _Rays(float(r), self.map.h) for r in sorted(set(self.ranges.tolist()))}
        self.targets: np.ndarray | None = None  # (M, 2) metres
        self._fields: list[np.ndarray | None] = [None] * len(self.ids)
        self._plan_step = -(10**9)
        self._plan_version = -1
        self._plan_cells = 0
        self._trav: np.ndarray | None = None
        self._best_d = np.full(len(self.ids), np.inf)  # best geodesic distance to target so far
        self._stall = np.zeros(len(self.ids), dtype=int)
        self.explore_until = 0.01  # fraction of the free area left unseen below which unknown cells lose their value
        self.dead = np.zeros_like(self.map.seen)
        self.w = 1.0
        self.travel_cost = 4e-4  # J given up per metre of travel, when choosing between placements
        self.en_route_share = 0.75  # what a travelling robot still sees of its share of the team's view, until it arrives
        self.wall_value = 0.5  # a wall cell is about half free space
        self.wall_lines = False  # rays stop in a wall cell only behind its walls (LearnedMap.blocking); off: in any wall cell
        self.swap_loss = 0.005  # fraction of a placement's value a swap between ranges may give up for shorter journeys
        self.restarts = 6  # randomised greedy restarts of the placement search per plan
        # Frontier exploration (see _explorers): a component of live unknown space worth
        # min(its area, the free area not yet seen) of at least this fraction of A gets a robot.
        self.explore_min = 0.02
        self.explore_budget = 0.4  # frontier journeys end within this fraction of the mission: then the team is placed
        # The sweep (see _sweep): every robot explores until little is left to see, at most
        # this fraction of the mission; then the team is placed.
        self.sweep_budget = 0.3
        self.sweep_arrive = 0.38  # the sweep ends when the team could not be placed by this fraction of the mission after it
        self.sweep_min = 0.005  # fraction of A a stand point must newly see to be worth going to
        self.sweep_left = 0.03  # the sweep is over once the live unknown space is less than this fraction of A
        self.sweep_window = 24  # steps over which the sweep must have seen sweep_rate * A more to go on
        self.sweep_rate = 0.01  # 0.02 ended office1's sweep (tuning set, noisy) at step 56 with 18% of A seen
        self._seen_log: list[tuple[int, float]] = []
        self.sweep_share = 0.25  # what a cell another robot will see is still worth to the next (it may not)
        self._sweeping = True
        self._holding = np.zeros(len(self.ids), dtype=bool)  # sweeping robots with no frontier worth going to
        self._live: np.ndarray | None = None
        self._exploring: dict[int, np.ndarray] = {}  # robot index -> the frontier point it heads for
        self._visited: list[np.ndarray] = []  # frontier points reached
        self._continue: set[int] = set()  # explorers that reached their point since the last plan
        self._explore_by: dict[int, int] = {}  # robot index -> the step by which it should be there
        self.switch_gain = 0.01  # relative gain in worth (below) a new plan needs to replace the targets
        self._cache: dict[float, dict[int, np.ndarray]] = {}
        self._block_prev = np.zeros(self.map.seen.shape, dtype=np.int8)
        self.horizon = int(mission.optimizer.iterations)  # steps in the mission: coverage counts every step
        self._best_J = -1.0  # best measured J so far, and the reported positions it was measured at
        self._best_x: np.ndarray | None = None
        self._arrived = False  # every robot reached its target since the last plan
        self._x = np.zeros((len(self.ids), 2))  # the reported positions of the current step
        # Refinement on measured J, once the team stands at its targets (see _refine).
        self.refine = True
        self._idle = False  # the plan due is an idle one: the map has not changed since the last
        self._J = -1.0  # J measured at the current step
        self._base: np.ndarray | None = None  # the configuration refined, commanded positions
        self._base_J = -1.0
        self._trial: np.ndarray | None = None  # the configuration tried last step
        self._refine_eps = 0.06 * mission.pose_noise  # a gain in measured J this small may be noise (0.003 at 0.05 m)

    def for_team(self, mission: Mission) -> Explorer:
        """A fresh Explorer for another team (robots keyed by id) keeping the learned map.

        The new team plans afresh on its first step; what was learned about the
        area (seen, wall and dead cells) is kept, whoever learned it.
        """
        other = Explorer(mission, max_step=self.max_step, replan=self.replan, grid=self.map)
        other.dead = self.dead.copy()
        return other

    # --- the Optimizer protocol ---------------------------------------------------------

    def observe(self, step: int, positions: np.ndarray, J: float) -> None:
        # The map is built from the polygons handed to propose; here we remember the best
        # configuration measured, so a plan that does not pay off can be undone.
        if J > self._best_J:
            self._best_J, self._best_x = float(J), np.array(positions, dtype=float)
        self._J = float(J)

    def propose(self, step: int, positions: np.ndarray, feasible: Feasibility) -> np.ndarray:
        x = np.asarray(positions, dtype=float)
        self._x = x
        for i, poly in enumerate(feasible.polygons):
            self.map.add(x[i], poly, float(self.ranges[i]))
        self._mark_dead(x)
        for i, t in list(self._exploring.items()):
            # Reached, or given up on (twice the journey's time and 20 steps): not again.
            if np.hypot(*(x[i] - t)) <= 2.0 * self.max_step or step > self._explore_by[i]:
                self._visited.append(t)
                del self._exploring[i]
                self._continue.add(i)
        if self.targets is None or self._due(step):
            before = None if self.targets is None else self.targets.copy()
            self._plan(x, feasible.separation, step)
            self._plan_step = step
            self._plan_version = self.map.version
            self._plan_cells = self._cells()
            if before is None or self.targets is None or not np.array_equal(before, self.targets):
                self._base, self._trial = None, None
        if self.refine and not self._sweeping:
            trial = self._refine(step, x, feasible)
            if trial is not None:
                return trial
        return self._move(step, x, feasible)

    def _mark_dead(self, x: np.ndarray) -> None:
        """Unknown cells the learned map says a robot sees where it stands (within r_i - 2h) but
        its polygon did not cover are not free, or not observable: dead. Every step, so a robot
        passing a gap in the learned walls closes it."""
        m = self.map
        unknown = m.unknown().reshape(-1)
        dead = self.dead.reshape(-1)
        block = self.blocking()
        for i, p in enumerate(x):
            r = float(self.ranges[i])
            c = np.flatnonzero(self._rays[r].masks(m, block, p[None])[0] & unknown)
            iy, ix = np.divmod(c, m.nx)
            dead[c[np.hypot(m.xc[ix] - p[0], m.yc[iy] - p[1]) < r - 2.0 * m.h]] = True

    # --- refinement on measured J ----------------------------------------------------------

    def _refine(self, step: int, x: np.ndarray, feasible: Feasibility) -> np.ndarray | None:
        """Once every robot stands at its target: one robot at a time tries a small move.

        The configuration refined (the base) starts as the targets. Each step one
        robot (in turn) is sent up to ``max_step`` in a direction drawn from the
        ``"explore"`` stream (robot id, step) while the others stand at the base
        (a robot whose try failed goes back in the same step); the J measured
        there next step replaces the base if higher by more than the noise
        allows. None while the team is still on its way.
        """
        assert self.targets is not None
        tol = 1e-6 + 4.0 * self.mission.pose_noise
        if self._base is None:
            if np.max(np.hypot(*(self.targets - x).T)) > tol:
                return None
            self._base, self._base_J, self._trial = self.targets.copy(), self._J, None
        elif self._trial is not None and np.max(np.hypot(*(self._trial - x).T)) <= tol and self._J > self._base_J + self._refine_eps:
            self._base, self._base_J = self._trial, self._J
            self.targets = self._trial.copy()
        M = len(self.ids)
        i = step % M
        g = stream(self.mission.seed, "explore", robot=self.ids[i], step=step)
        th = g.uniform(0.0, 2.0 * math.pi, size=8)
        length = self.max_step * g.choice([1.0, 0.5, 0.25], size=8)
        # The others go back to the base, within the motion limit (noise and a failed try
        # may have left them off it).
        back = self._base - x
        norm = np.maximum(np.hypot(*back.T), 1e-12)
        home = x + back * np.minimum(1.0, self.max_step / norm)[:, None]
        for t, L in zip(th, length):
            p = self._base[i] + L * np.array([math.cos(t), math.sin(t)])
            if np.hypot(*(p - x[i])) > self.max_step:
                continue
            y = home.copy()
            y[i] = p
            if feasible(y[None])[0]:
                self._trial = self._base.copy()
                self._trial[i] = p
                return y
        self._trial = None
        return home if feasible(home[None])[0] else None

    # --- planning -----------------------------------------------------------------------

    def _cells(self) -> int:
        return int(np.count_nonzero(self.map.seen)) + int(np.count_nonzero(self.map.wall))

    def _due(self, step: int) -> bool:
        """Re-plan every ``replan`` steps while the map grows by more than a sliver, and
        every ``4 * replan`` steps on any change (noise keeps adding a few cells)."""
        since = step - self._plan_step
        if self._continue and since >= 2:
            return True  # an explorer reached its frontier point: on to the next
        if self._sweeping and self.targets is not None and since >= 2:
            there = np.hypot(*(self.targets - self._x).T) <= 2.0 * self.max_step
            if np.any(there & ~self._holding):
                return True  # a sweeping robot reached its stand point: on to the next
        if since < self.replan:
            return False
        if self.targets is not None and not self._arrived and np.all(np.hypot(*(self.targets - self._x).T) <= self.max_step):
            # Arrived: check once what the plan promised against what is now known.
            self._arrived = True
            return True
        if self.map.version == self._plan_version:
            # Nothing new seen: every 2 * replan steps, once the team has arrived, try one more
            # randomised placement (the search goes on while the team stands still).
            self._idle = self._arrived and since >= 2 * self.replan
            # While sweeping, a team that sees nothing new must still find out that the sweep
            # has stopped paying (a robot holding sees nothing new).
            return self._idle or self._sweeping
        grown = (self._cells() - self._plan_cells) * self.map.h**2
        return grown > 0.002 * self.mission.free_area or since >= 4 * self.replan

    def _traversable(self, x: np.ndarray) -> np.ndarray:
        m, h = self.map, self.map.h
        near_wall = _shift_or(m.solid(), math.ceil((self.mission.radius + self.margin) / h))
        near_unknown = _shift_or(m.unknown(), math.ceil(self.mission.radius / h))
        trav = m.seen & ~near_wall & ~near_unknown
        # Keep the part connected to some robot (flood fill through traversable cells).
        iy, ix, ok = m.cell(x)
        reach = np.zeros_like(trav)
        reach[iy[ok], ix[ok]] = True
        reach &= trav
        if not reach.any():
            return trav
        while True:
            grown = _shift_or(reach, 1) & trav
            if np.array_equal(grown, reach):
                return reach
            reach = grown

    def _values(self) -> np.ndarray:
        """(ny*nx,) planner value of each cell: 1 seen, w live unknown, 0 otherwise (see the docstring)."""
        m = self.map
        free = m.seen & ~m.wall
        open_ = m.unknown() & ~self.dead
        # Unknown cells connected to seen free space through non-wall cells, through gaps of
        # at least 3 cells: a gap of one or two cells between wall cells (a corner of the
        # learned walls not yet seen) is no door, and would make a whole unseen region
        # outside the walls worth exploring.
        passable = open_ & ~_shift_or(~open_ & ~free, 1)
        live = _shift_or(free, 1) & passable
        while True:
            grown = _shift_or(live, 1) & passable
            if np.array_equal(grown, live):
                break
            live = grown
        live |= _shift_or(live, 1) & open_  # and the cells along the walls of what is live
        remaining = self.mission.free_area - m.seen_area
        live_area = float(np.count_nonzero(live)) * m.h * m.h
        if live_area <= 0.0:
            w = 0.0
        elif remaining > self.explore_until * self.mission.free_area:
            w = 1.0
        else:
            w = max(0.0, min(1.0, remaining / live_area))
        self.w = w
        self._live = live
        v = np.where(free, 1.0, np.where(live, w, np.where(m.wall, self.wall_value, 0.0)))
        return v.reshape(-1).astype(np.float32)

    def _known(self) -> np.ndarray:
        """(ny*nx,) value of each cell counting only what has been seen: 1 free, 1/2 wall."""
        m = self.map
        return np.where(m.seen & ~m.wall, 1.0, np.where(m.wall, self.wall_value, 0.0)).reshape(-1).astype(np.float32)

    def blocking(self) -> np.ndarray:
        """What stops the learned map's rays (:meth:`LearnedMap.blocking`); every wall cell whole with ``wall_lines`` off."""
        if self.wall_lines:
            return self.map.blocking()
        return (4 * self.map.wall).astype(np.int8)

    def _cell_masks(self, r: float, block: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Masks of the lattice cells for range r, reusing those no new blocking cell could change."""
        m = self.map
        keys = cells[:, 0] * m.nx + cells[:, 1]
        cache = self._cache.setdefault(r, {})
        out = np.zeros((len(cells), m.nx * m.ny), dtype=bool)
        todo = [k for k, key in enumerate(keys.tolist()) if key not in cache]
        have = [k for k in range(len(keys)) if k not in set(todo)]
        for k in have:
            out[k] = cache[int(keys[k])]
        if todo:
            t = np.array(todo)
            fresh = self._rays[r].cell_masks(m, block, cells[t])
            out[t] = fresh
            for k, row in zip(t.tolist(), fresh):
                cache[int(keys[k])] = row
        return out

    def _invalidate(self, block: np.ndarray) -> None:
        """Drop cached masks that a cell which became blocking since the last plan can change.

        Blocking a cell changes what a point sees only if that point saw the cell.
        """
        changed = np.flatnonzero((block > self._block_prev).reshape(-1))
        self._block_prev = block.copy()
        if len(changed) == 0:
            return
        for cache in self._cache.values():
            stale = [key for key, row in cache.items() if row[changed].any()]
            for key in stale:
                del cache[key]

    def _plan(self, x: np.ndarray, separation: float, step: int = 0) -> None:
        m = self.map
        trav = self._traversable(x)
        self._trav = trav
        block = self.blocking()
        self._invalidate(block)
        values = self._values()
        cells = np.argwhere(trav)  # (n, 2): iy, ix
        if len(cells) == 0:
            self.targets = x.copy() if self.targets is None else self.targets
            return
        spacing = max(0.5, math.sqrt(len(cells) * m.h * m.h / 350.0))
        stride = max(1, round(spacing / m.h))
        lattice = cells[(cells[:, 0] % stride == 0) & (cells[:, 1] % stride == 0)]
        extra = np.concatenate([x] + ([self.targets] if self.targets is not None else []))
        ey, ex, eok = m.cell(extra)
        extra = extra[eok & trav[ey, ex]]
        cand = np.concatenate([np.stack([m.xc[lattice[:, 1]], m.yc[lattice[:, 0]]], axis=1), extra])
        masks = {}
        for r, rays in self._rays.items():
            masks[r] = np.concatenate([self._cell_masks(r, block, lattice), rays.masks(m, block, extra)])
        # Geodesic travel from each robot; a robot off the traversable set (packed against a
        # wall or another robot, or in noise) starts from the nearest traversable cell.
        free_cells = np.argwhere(trav)
        reach = []
        for p, iy, ix in zip(x, *m.cell(x)[:2]):
            if trav[iy, ix]:
                reach.append(_geodesic(trav, (int(iy), int(ix))) * m.h)
                continue
            near = free_cells[np.argmin(np.hypot(m.yc[free_cells[:, 0]] - p[1], m.xc[free_cells[:, 1]] - p[0]))]
            hop = float(np.hypot(m.yc[near[0]] - p[1], m.xc[near[1]] - p[0]))
            reach.append(_geodesic(trav, (int(near[0]), int(near[1]))) * m.h + hop)
        if self._sweeping and step >= 0.1 * self.horizon:
            # Over once the journey to where the team would be placed now, on what it has
            # seen, would end after ``sweep_arrive`` of the mission. (Counting unseen space
            # would place robots at the far frontiers the sweep is still heading for.)
            t = self._place(cand, masks, self._known(), block, trav, separation + 0.05, [None])[0]
            _, di = self._travel(x, t, reach, detour=False)
            if np.all(np.isfinite(di)) and step + float(np.max(di)) / self.max_step >= self.sweep_arrive * self.horizon:
                self._sweeping = False
        if self._sweeping:
            sweep = self._sweep(x, step, cand, masks, reach, block)
            if sweep is not None:
                self.targets = sweep
                for i, t in enumerate(sweep):
                    ty, tx, _ = m.cell(t[None])
                    self._fields[i] = _geodesic(trav, (int(ty[0]), int(tx[0])))
                self._best_d = np.full(len(x), np.inf)
                self._arrived = False
                return
            self._sweeping = False  # little left to see, or out of time: place the team
            self._holding[:] = False
        sep = separation + 0.05
        # Starts: greedy, and (to keep robots on their side when a mirror placement is
        # as good) the old targets and the current positions.
        # An idle plan (the map unchanged) replaces the greedy start, which would repeat
        # itself, by a randomised greedy one (each robot among its best few candidates).
        g = stream(self.mission.seed, "explore", step=step)
        idle, self._idle = self._idle, False
        rng = g if idle else None
        starts: list[np.ndarray | None] = [None]
        for s in (self.targets, x, self._best_x):
            s = None if s is None else self._snap(s, trav)
            if s is not None:
                starts.append(s)
        lam = self.travel_cost * self.mission.free_area / (m.h * m.h)  # cells of value per metre
        restarts = [g] * self.restarts  # drawn one after the other from the same stream
        placements = self._place(cand, masks, values, block, trav, sep, starts, rng, restarts)
        # Choose between the new plan, the current targets and the best configuration measured
        # by the coverage they give summed over the rest of the mission, travel included.
        known = self._known()
        left = max(1, self.horizon - step)
        now = self._score_of(x, list(range(len(x))), known, block)

        def worth(t: np.ndarray | None) -> float:
            if t is None:
                return -np.inf
            if not np.all(m.cell(t)[2]):
                return -np.inf
            # While travelling: robots within _STAY of their target keep their view; each of
            # the others adds its target's view when it arrives, and until then sees en_route_share of its
            # share of what the team sees now (known cells; _en_route).
            # A journey pays only if it arrives early enough for the gain to outweigh what is
            # left behind.
            d, _ = self._travel(x, t, reach, detour=True)
            # Weighed as it will be driven: its places matched to the robots as _assign will.
            perm = self._matching(d, t, values, block)
            t, d = t[perm], d[:, perm]
            di = self._shortest(d)
            stay = [i for i in range(len(x)) if np.min(np.where(self.ranges == self.ranges[i], d[i], np.inf)) <= _STAY]
            views = self._at(t, block)[1]
            after = self._covered(views, values)
            cov = np.zeros(m.nx * m.ny, dtype=bool)
            for i in stay:
                cov |= self._rays[float(self.ranges[i])].masks(m, block, x[i][None])[0]
            moving = np.flatnonzero(di > _STAY)
            arrive = np.minimum(di[moving] / self.max_step, float(left))  # steps
            order = np.argsort(arrive, kind="stable")
            seen = [float(known[cov].sum())]
            for k in order.tolist():
                cov |= views[int(moving[k])]
                seen.append(float(known[cov].sum()))
            T = float(arrive[order[-1]]) if len(order) else 0.0
            # The journey's length breaks ties (mirror placements), once over the mission, not per step.
            return (_en_route(now, arrive[order], np.array(seen), self.en_route_share) + (left - T) * after - lam * float(np.sum(di))) / left

        # Every start's placement is an option: the placement search alone cannot weigh a
        # better placement against the journey to it.
        options = [(worth(self.targets), 0, self.targets)] + [(worth(t), 1, t) for t in placements]
        if self.targets is not None:
            # And the current targets with one robot (then two) moved, travel weighed: what the
            # search finds may need the whole team to travel, a journey that does not pay.
            # A target whose cell stopped being traversable (a wall seen near it) is relocated
            # from the traversable cell nearest to it.
            base = self._snap(self.targets, trav)
            if base is not None:
                options += [(worth(t), 1, t) for t in self._relocations(base, cand, masks, values, block, trav, sep, reach, left)]
        if self._best_x is not None:
            options.append((worth(self._best_x), 2, self._best_x))
        keep = options[0][0]
        best = max(options[1:], key=lambda o: o[0])
        if self.targets is None or best[0] > keep + self.switch_gain * abs(keep):
            chosen = best[2]
        else:
            chosen = self.targets
        if chosen is not self.targets:
            self._arrived = False
        self.targets = self._assign(x, np.array(chosen, dtype=float), trav, values, block)
        # Once the team stands where the placement wants it (which explores only as far as a
        # range past the frontier), robots go on to the frontier; one that reached its frontier
        # point goes on from there at once.
        # Before that, a component no robot's target sees into is explored too.
        rest = set(range(len(x))) - set(self._exploring) - self._continue
        passes: list[tuple[set[int], np.ndarray | None]] = [(self._continue - set(self._exploring), None)]
        if self._arrived or idle:
            passes.append((rest, None))
        elif rest:
            passes.append((rest, np.logical_or.reduce(self._at(self.targets, block)[1]).reshape(m.ny, m.nx)))
        self._continue = set()
        for robots, seen_by in passes:
            if not robots:
                continue
            fresh = self._explorers(x, trav, reach, left, robots, seen_by)
            self._exploring.update(fresh)
            for i, t in fresh.items():
                ty, tx, _ = m.cell(t[None])
                self._explore_by[i] = step + int(2.0 * reach[i][ty[0], tx[0]] / self.max_step) + 20
        for i, t in self._exploring.items():
            self.targets[i] = t
            ty, tx, _ = m.cell(t[None])
            self._fields[i] = _geodesic(trav, (int(ty[0]), int(tx[0])))
            self._arrived = False

    def _snap(self, pts: np.ndarray, trav: np.ndarray, *, within: float = 1.0) -> np.ndarray | None:
        """``pts`` ((M, 2) metres) with each point off the traversable cells moved to the centre of
        the nearest traversable cell; None if one is off the grid or farther than ``within``."""
        m = self.map
        iy, ix, ok = m.cell(pts)
        if not np.all(ok):
            return None
        off = np.flatnonzero(~trav[iy, ix])
        if not len(off):
            return pts
        cells = np.argwhere(trav)
        if not len(cells):
            return None
        centres = np.stack([m.xc[cells[:, 1]], m.yc[cells[:, 0]]], axis=1)
        out = pts.copy()
        for i in off.tolist():
            d = np.hypot(*(centres - pts[i]).T)
            k = int(np.argmin(d))
            if d[k] > within:
                return None
            out[i] = centres[k]
        return out

    def _relocations(
        self, base: np.ndarray, cand: np.ndarray, masks: dict[float, np.ndarray], values: np.ndarray, block: np.ndarray, trav: np.ndarray, sep: float, reach: list[np.ndarray], left: int
    ) -> list[np.ndarray]:
        """Placements that move one robot of ``base`` to where it adds most, or swap two of different ranges, travel weighed; then one more such move.

        The placement search weighs no journey: on a map seen late, its best
        placements can reshuffle the whole team (the slowest robot 20 m away), a
        journey that never pays, while moving a single robot would. A robot's
        move to candidate c is worth ((left - T) * (gain(c) - here) - T * here / 2)
        / left, T its geodesic travel in steps: what it adds there, for the steps
        left after it arrives, against about half of what only it sees now, lost
        on the way (``worth`` in _plan weighs the options properly). A swap of
        robots i and j is weighed alike, T the longer of the two journeys.
        """
        fm = {r: mk.astype(np.float32) for r, mk in masks.items()}
        x, mk = self._at(base, block)
        cy, cx, _ = self.map.cell(cand)
        M = len(x)
        out: list[np.ndarray] = []
        mixed = len(set(self.ranges.tolist())) > 1
        for _ in range(2):
            best: tuple[float, dict[int, tuple[np.ndarray, np.ndarray]]] | None = None  # score, robot -> (place, mask)
            for i in range(M):
                others = [j for j in range(M) if j != i]
                gain = self._gains(i, x, mk, cand, fm, values, others, sep)
                cov = np.logical_or.reduce([mk[j] for j in others]) if others else np.zeros_like(mk[0])
                here = float(values[mk[i] & ~cov].sum())
                T = np.minimum(reach[i][cy, cx] / self.max_step, float(left))
                ok = np.isfinite(gain)
                score = np.where(ok, ((left - T) * (np.where(ok, gain, 0.0) - here) - 0.5 * T * here) / left, -np.inf)
                k = int(np.argmax(score))
                if np.isfinite(score[k]) and score[k] > 0 and (best is None or score[k] > best[0]):
                    best = (float(score[k]), {i: (cand[k], masks[float(self.ranges[i])][k])})
            if mixed:
                # Two robots of different ranges trading places: the longer range where it sees more.
                xy, xx, _ = self.map.cell(x)
                total = self._covered(mk, values)
                for i in range(M):
                    for j in range(i + 1, M):
                        if self.ranges[i] == self.ranges[j]:
                            continue
                        T_ = min(max(float(reach[i][xy[j], xx[j]]), float(reach[j][xy[i], xx[i]])) / self.max_step, float(left))
                        trial = list(mk)
                        trial[i] = self._rays[float(self.ranges[i])].masks(self.map, block, x[j][None])[0]
                        trial[j] = self._rays[float(self.ranges[j])].masks(self.map, block, x[i][None])[0]
                        rest = [mk[q] for q in range(M) if q not in (i, j)]
                        here = total - (self._covered(rest, values) if rest else 0.0)
                        sc = ((left - T_) * (self._covered(trial, values) - total) - 0.5 * T_ * here) / left
                        if sc > 0 and (best is None or sc > best[0]):
                            best = (sc, {i: (x[j].copy(), trial[i]), j: (x[i].copy(), trial[j])})
            if best is None:
                break
            x, mk = x.copy(), list(mk)
            for i, (p, mask) in best[1].items():
                x[i], mk[i] = p, mask
            x, mk = self._pattern(x, mk, values, block, trav, sep)
            out.append(x)
        return out

    def _sweep(self, x: np.ndarray, step: int, cand: np.ndarray, masks: dict[float, np.ndarray], reach: list[np.ndarray], block: np.ndarray) -> np.ndarray | None:
        """Targets of the exploration sweep, or None once it is over.

        Every robot goes where it newly sees the most live unknown space per
        metre of travel: a stand point c (a lattice candidate, or the robot's
        current target, kept if still worth it) is worth U(c) / (d_i(c) + r_i),
        with U the live unknown cells its learned view covers (a cell a robot
        chosen before covers counts ``sweep_share``), d_i the geodesic travel.
        Robots are chosen greedily, best pair first, so the team spreads over
        the frontiers. A robot with no stand point that shows ``sweep_min`` * A
        of live unknown space holds; when none has one the sweep is over, as it
        is by the other rules of the module docstring (2').
        """
        m = self.map
        A = self.mission.free_area
        if self._live is None or step >= self.sweep_budget * self.horizon or A - m.seen_area <= self.explore_until * A:
            return None
        if np.count_nonzero(self._live) * m.h * m.h < self.sweep_left * A:
            return None
        self._seen_log.append((step, m.seen_area))
        past = [a for s_, a in self._seen_log if s_ <= step - self.sweep_window]
        if past and m.seen_area - past[-1] < self.sweep_rate * A:
            return None  # the sweep has stopped paying: little new seen lately
        unclaimed = self._live.reshape(-1).astype(np.float32)
        need = self.sweep_min * A / (m.h * m.h)
        cy, cx, _ = m.cell(cand)
        M = len(x)
        # The current targets, each a candidate of its own robot only.
        own: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        if self.targets is not None:
            ty, tx, tok = m.cell(self.targets)
            for i in range(M):
                if not self._holding[i] and tok[i] and np.hypot(*(self.targets[i] - x[i])) > 2.0 * self.max_step:
                    mk = self._rays[float(self.ranges[i])].masks(m, block, self.targets[i][None])[0]
                    own[i] = (self.targets[i].copy(), mk, float(reach[i][ty[i], tx[i]]))
        fm = {r: mk.astype(np.float32) for r, mk in masks.items()}
        out = x.copy()
        holding = np.ones(M, dtype=bool)
        free = list(range(M))
        live = unclaimed.copy()
        raw = {r: f @ live for r, f in fm.items()}  # live cells seen, claimed or not: what makes a stand point worth going to
        while free:
            gains = {r: f @ unclaimed for r, f in fm.items()}
            best: tuple[float, int, np.ndarray, np.ndarray] | None = None
            for i in free:
                r = float(self.ranges[i])
                U = gains[r]
                d = reach[i][cy, cx]
                score = np.where((raw[r] >= need) & np.isfinite(d), U / (d + r), -np.inf)
                k = int(np.argmax(score))
                pick = (float(score[k]), i, cand[k], masks[r][k])
                if i in own:
                    t, mk, dt = own[i]
                    u = float(unclaimed[mk].sum())
                    if float(live[mk].sum()) >= need and np.isfinite(dt) and u / (dt + r) >= pick[0]:
                        pick = (u / (dt + r), i, t, mk)
                if np.isfinite(pick[0]) and (best is None or pick[0] > best[0]):
                    best = pick
            if best is None:
                break
            _, i, t, mk = best
            out[i], holding[i] = t, False
            unclaimed[mk] *= self.sweep_share
            free.remove(i)
        if holding.all():
            return None
        self._holding = holding
        return out

    def _travel(self, x: np.ndarray, t: np.ndarray, reach: list[np.ndarray], *, detour: bool) -> tuple[np.ndarray, np.ndarray]:
        """Journeys from positions ``x`` to targets ``t`` ((M, 2) metres each): (d, di).

        d[i, j] is robot i's geodesic travel to target j over the traversable cells
        (``reach``); with ``detour``, where no traversable path is known, the straight
        line at a detour's price (1.5 times), else inf. di[j] is the shortest d[i, j]
        over the robots i of target j's range (robots of equal range may swap).
        """
        ty, tx, _ = self.map.cell(t)
        d = np.array([[reach[i][ty[j], tx[j]] for j in range(len(t))] for i in range(len(x))])
        if detour:
            d = np.where(np.isfinite(d), d, 1.5 * np.hypot(*(x[:, None, :] - t[None, :, :]).transpose(2, 0, 1)))
        return d, self._shortest(d)

    def _shortest(self, d: np.ndarray) -> np.ndarray:
        """di[j]: the shortest journey d[i, j] over the robots i of target j's range (:meth:`_travel`)."""
        same = self.ranges[:, None] == self.ranges[None, :]
        return np.min(np.where(same, d, np.inf), axis=0)

    def _explorers(self, x: np.ndarray, trav: np.ndarray, reach: list[np.ndarray], left: int, robots: set[int], seen_by: np.ndarray | None = None) -> dict[int, np.ndarray]:
        """Robots sent to the frontier: robot index -> the point it heads for.

        The placement alone sees only as far as a robot's range past a frontier,
        so a corridor leading to unseen rooms is worth little to it. Here each
        connected component of live unknown space worth min(its area, A -
        area(seen)) >= ``explore_min`` * A, largest first, gets the robot nearest
        to it (geodesic, over traversable cells) among ``robots`` not yet sent
        (at most half the team explores; a component whose frontier an
        explorer already heads for is taken, and with ``seen_by`` one that
        the placement's views reach into is left to it), if the journey takes
        at most half the steps left and ends within the first
        ``explore_budget`` of the mission (exploring later would cost more
        coverage on the way than it can win back). The robot heads for the traversable cell nearest to it within
        radius + 2 cells of the component's frontier through free cells, away
        from the frontier points reached before (``_VISITED``).
        """
        m = self.map
        remaining = self.mission.free_area - m.seen_area
        need = self.explore_min * self.mission.free_area
        if self._live is None or remaining < need:
            return {}
        labels, sizes = _components(self._live)
        free = m.seen & ~m.wall
        k = math.ceil(self.mission.radius / m.h) + 2
        out: dict[int, np.ndarray] = {}
        limit = max(1, len(x) // 2) - len(self._exploring)
        heading = [tuple(c) for c in np.stack(m.cell(np.array(list(self._exploring.values())).reshape(-1, 2))[:2], axis=1).tolist()]
        seen_pts = np.array(self._visited) if self._visited else np.zeros((0, 2))
        for c in np.argsort(-sizes, kind="stable").tolist():
            if len(out) >= limit or min(float(sizes[c]) * m.h * m.h, remaining) < need:
                break
            # Stand points: traversable, within k cells of the component's frontier (the seen
            # free cells next to it) through free cells, so never behind a wall.
            near = free & _shift_or(labels == c + 1, 1)
            for _ in range(k):
                near = _shift_or(near, 1) & free
            if seen_by is not None and (seen_by & (labels == c + 1)).any():
                continue  # the placement already looks into it
            stand = near & trav
            if not stand.any() or any(stand[c_] for c_ in heading):
                continue
            cells = np.argwhere(stand)
            pts = np.stack([m.xc[cells[:, 1]], m.yc[cells[:, 0]]], axis=1)
            if len(seen_pts):
                far = np.min(np.sum((pts[:, None, :] - seen_pts[None, :, :]) ** 2, axis=2), axis=1) > _VISITED**2
                cells, pts = cells[far], pts[far]
                if len(cells) == 0:
                    continue
            best: tuple[float, int, int] | None = None
            for i in sorted(robots):
                if i in out:
                    continue
                d = reach[i][cells[:, 0], cells[:, 1]]
                j = int(np.argmin(d))
                arrive = self.horizon - left + d[j] / self.max_step  # the step it would get there
                if np.isfinite(d[j]) and d[j] / self.max_step <= left / 2.0 and arrive <= self.explore_budget * self.horizon and (best is None or d[j] < best[0]):
                    best = (float(d[j]), i, j)
            if best is not None:
                out[best[1]] = pts[best[2]].copy()
        return out

    def _score_of(self, pts: np.ndarray, robots: list[int], values: np.ndarray, block: np.ndarray) -> float:
        """Value (cells) of what robots ``robots`` see from ``pts`` ((len(robots), 2) metres)."""
        cov = np.zeros(self.map.nx * self.map.ny, dtype=bool)
        for i, p in zip(robots, pts):
            cov |= self._rays[float(self.ranges[i])].masks(self.map, block, p[None])[0]
        return float(values[cov].sum())

    def _place(
        self,
        cand: np.ndarray,
        masks: dict[float, np.ndarray],
        values: np.ndarray,
        block: np.ndarray,
        trav: np.ndarray,
        sep: float,
        starts: list[np.ndarray | None],
        rng: np.random.Generator | None = None,
        restarts: Sequence[np.random.Generator] = (),
    ) -> list[np.ndarray]:
        """One placement (targets, (M, 2) metres) per start.

        Each start (None: greedy, largest range first; an (M, 2) array: those
        positions) is improved by coordinate ascent over the candidates, then by
        pattern moves off the lattice, on J_hat alone; the caller weighs the
        journeys.
        """
        fm = {r: mk.astype(np.float32) for r, mk in masks.items()}
        out = []
        for init in starts:
            if init is None:
                # Greedy, then randomised greedy restarts (each robot among its best few
                # candidates), searched side by side: the best after coordinate ascent goes on.
                x, mk = self._search(cand, masks, fm, values, sep, [rng, *restarts])
            else:
                x, mk = self._ascent(*self._at(init, block), cand, masks, fm, values, sep)
            x, _ = self._pattern(x, mk, values, block, trav, sep)
            out.append(x)
        return out

    def _search(
        self, cand: np.ndarray, masks: dict[float, np.ndarray], fm: dict[float, np.ndarray], values: np.ndarray, sep: float, gens: list[np.random.Generator | None]
    ) -> tuple[np.ndarray, list[np.ndarray]]:
        """Greedy placements (``None``: deterministic, else randomised by that generator),
        each improved by coordinate ascent over the candidates; the best one.

        The R placements are searched together: a robot's gains in all of them are
        one (C, N) x (N, R) product, which costs little more than one of them alone.
        """
        R, M = len(gens), len(self.ids)
        order = np.argsort(-self.ranges, kind="stable").tolist()
        idx = np.zeros((R, M), dtype=np.int64)
        placed: list[int] = []

        def gains(i: int, others: list[int]) -> np.ndarray:
            """(C, R): value robot i adds at each candidate in each placement, -inf too close to another robot."""
            if others:
                cov = np.logical_or.reduce([masks[float(self.ranges[j])][idx[:, j]] for j in others])  # (R, N)
            else:
                cov = np.zeros((R, values.size), dtype=bool)
            G = fm[float(self.ranges[i])] @ np.where(cov, np.float32(0.0), values[None, :]).T
            for j in others:
                G[np.sum((cand[:, None, :] - cand[idx[:, j]][None, :, :]) ** 2, axis=2) < sep * sep] = -np.inf
            return G

        for i in order:
            G = gains(i, placed)
            for q, g in enumerate(gens):
                k = int(np.argmax(G[:, q]))
                if g is not None:
                    top = np.argsort(-G[:, q], kind="stable")[:4]
                    top = top[np.isfinite(G[top, q])]
                    k = int(top[g.integers(len(top))]) if len(top) else k
                idx[q, i] = k
            placed.append(i)
        for _ in range(6):
            improved = False
            for i in order:
                others = [j for j in range(M) if j != i]
                G = gains(i, others)
                here = G[idx[:, i], np.arange(R)]
                k = np.argmax(G, axis=0)
                better = G[k, np.arange(R)] > here + 1e-6
                idx[better, i] = k[better]
                improved |= bool(better.any())
            if not improved:
                break
        mks = [[masks[float(self.ranges[i])][idx[q, i]] for i in range(M)] for q in range(R)]
        q = max(range(R), key=lambda q: self._covered(mks[q], values))
        return cand[idx[q]].copy(), mks[q]

    @staticmethod
    def _covered(mk: list[np.ndarray], values: np.ndarray) -> float:
        return float(values[np.logical_or.reduce(mk)].sum())

    def _at(self, x: np.ndarray, block: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        return x.copy(), [self._rays[float(self.ranges[i])].masks(self.map, block, p[None])[0] for i, p in enumerate(x)]

    def _gains(self, i: int, x: np.ndarray, mk: list[np.ndarray], cand: np.ndarray, fm: dict[float, np.ndarray], values: np.ndarray, others: list[int], sep: float) -> np.ndarray:
        """(C,) value robot i would add at each candidate given the robots ``others``; -inf if too close to one."""
        cov = np.zeros_like(mk[0])
        for j in others:
            cov |= mk[j]
        gain = fm[float(self.ranges[i])] @ (values * ~cov)
        for j in others:
            gain = np.where(np.sum((cand - x[j]) ** 2, axis=1) >= sep * sep, gain, -np.inf)
        return gain

    def _ascent(self, x: np.ndarray, mk: list[np.ndarray], cand: np.ndarray, masks: dict[float, np.ndarray], fm: dict[float, np.ndarray], values: np.ndarray, sep: float) -> tuple[np.ndarray, list[np.ndarray]]:
        """Coordinate ascent: each robot in turn to its best candidate given the others."""
        M = len(self.ids)
        x, mk = x.copy(), list(mk)
        for _ in range(6):
            improved = False
            for i in np.argsort(-self.ranges, kind="stable").tolist():
                others = [j for j in range(M) if j != i]
                gain = self._gains(i, x, mk, cand, fm, values, others, sep)
                k = int(np.argmax(gain))
                cov = np.logical_or.reduce([mk[j] for j in others]) if others else np.zeros_like(mk[0])
                if gain[k] > float(values[mk[i] & ~cov].sum()) + 1e-6:
                    x[i], mk[i] = cand[k], masks[float(self.ranges[i])][k]
                    improved = True
            if not improved:
                break
        return x, mk

    def _pattern(self, x: np.ndarray, mk: list[np.ndarray], values: np.ndarray, block: np.ndarray, trav: np.ndarray, sep: float) -> tuple[np.ndarray, list[np.ndarray]]:
        """Pattern moves off the lattice: 8 directions, steps halving from 0.4 m to 0.1 m."""
        M = len(self.ids)
        x, mk = x.copy(), list(mk)
        dirs = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)
        dirs /= np.hypot(dirs[:, 0], dirs[:, 1])[:, None]
        for h in (0.4, 0.2, 0.1):
            for i in np.argsort(-self.ranges, kind="stable").tolist():
                others = [j for j in range(M) if j != i]
                cov = np.logical_or.reduce([mk[j] for j in others]) if others else np.zeros_like(mk[0])
                here = float(values[mk[i] & ~cov].sum())
                trial = x[i] + h * dirs
                iy, ix, ok = self.map.cell(trial)
                ok &= trav[iy, ix]
                for j in others:
                    ok &= np.sum((trial - x[j]) ** 2, axis=1) >= sep * sep
                if not ok.any():
                    continue
                tm = self._rays[float(self.ranges[i])].masks(self.map, block, trial[ok])
                gains = (tm & ~cov[None]).astype(np.float32) @ values
                k = int(np.argmax(gains))
                if gains[k] > here + 1e-6:
                    x[i], mk[i] = trial[ok][k], tm[k]
        return x, mk

    def _assign(self, x: np.ndarray, targets: np.ndarray, trav: np.ndarray, values: np.ndarray | None = None, block: np.ndarray | None = None) -> np.ndarray:
        """Permute targets among robots to shorten the journeys; compute navigation fields.

        Robots of equal range swap whenever that shortens the summed path. With
        ``values`` and ``block``, robots of different ranges swap too when that
        shortens the longest journey and costs at most ``swap_loss`` of the
        placement's value (the team's coverage rises only as its last robot
        arrives).
        """
        m = self.map
        M = len(self.ids)
        ty, tx, _ = m.cell(targets)
        fields = [_geodesic(trav, (int(ty[j]), int(tx[j]))) for j in range(M)]
        ry, rx, _ = m.cell(x)
        cost = np.array([[fields[j][ry[i], rx[i]] if np.isfinite(fields[j][ry[i], rx[i]]) else 1e6 + np.hypot(*(x[i] - targets[j])) for j in range(M)] for i in range(M)])
        perm = self._matching(cost, targets, values, block)
        self._fields = [fields[perm[i]] for i in range(M)]
        self._best_d = np.full(M, np.inf)
        # The stall counters survive re-plans (a plan every 8 steps must not hide a stuck robot).
        return targets[perm].copy()

    def _matching(self, cost: np.ndarray, targets: np.ndarray, values: np.ndarray | None = None, block: np.ndarray | None = None) -> np.ndarray:
        """Robot i's target is targets[perm[i]]: robots of equal range swap while that shortens the
        summed journey (``cost[i, j]``: robot i to target j, metres; inf counts as 1e6); with
        ``values`` and ``block``, robots of different ranges then swap too (:meth:`_swap_ranges`)."""
        M = len(self.ids)
        cost = np.where(np.isfinite(cost), cost, 1e6)
        perm = np.arange(M)
        improved = True
        while improved:  # pairwise swaps among equal ranges until none helps
            improved = False
            for a in range(M):
                for b in range(a + 1, M):
                    if self.ranges[a] != self.ranges[b]:
                        continue
                    if cost[a, perm[b]] + cost[b, perm[a]] < cost[a, perm[a]] + cost[b, perm[b]] - 1e-9:
                        perm[a], perm[b] = perm[b], perm[a]
                        improved = True
        if values is not None and block is not None and len(set(self.ranges.tolist())) > 1:
            perm = self._swap_ranges(targets, cost, perm, values, block)
        return perm

    def _swap_ranges(self, targets: np.ndarray, cost: np.ndarray, perm: np.ndarray, values: np.ndarray, block: np.ndarray) -> np.ndarray:
        """Pairwise swaps between robots of different ranges that shorten the longest journey
        (then the summed path) while the placement keeps all but ``swap_loss`` of its value."""
        M = len(perm)
        rays = {float(r): self._rays[float(r)] for r in self.ranges}

        def masks(p: np.ndarray) -> list[np.ndarray]:
            return [rays[float(self.ranges[i])].masks(self.map, block, targets[p[i]][None])[0] for i in range(M)]

        mk = masks(perm)
        floor = (1.0 - self.swap_loss) * self._covered(mk, values)
        for _ in range(M):
            span = cost[np.arange(M), perm]
            worst, total = float(np.max(span)), float(np.sum(span))
            best: tuple[float, float, np.ndarray, list[np.ndarray]] | None = None
            for a in range(M):
                for b in range(a + 1, M):
                    if self.ranges[a] == self.ranges[b]:
                        continue
                    q = perm.copy()
                    q[a], q[b] = perm[b], perm[a]
                    s = cost[np.arange(M), q]
                    key = (float(np.max(s)), float(np.sum(s)))
                    if key >= (worst - 1e-9, total - 1e-9) or (best is not None and key >= best[:2]):
                        continue
                    trial = list(mk)
                    trial[a] = rays[float(self.ranges[a])].masks(self.map, block, targets[q[a]][None])[0]
                    trial[b] = rays[float(self.ranges[b])].masks(self.map, block, targets[q[b]][None])[0]
                    if self._covered(trial, values) >= floor:
                        best = (key[0], key[1], q, trial)
            if best is None:
                break
            perm, mk = best[2], best[3]
        return perm

    # --- motion -------------------------------------------------------------------------

    def _phi(self, i: int, pts: np.ndarray) -> np.ndarray:
        """Navigation function of robot i at ``pts`` ((n, 2) metres): geodesic metres to its target."""
        f = self._fields[i]
        assert f is not None and self.targets is not None
        iy, ix, ok = self.map.cell(pts)
        d = f[iy, ix] * self.map.h
        # Within the target's cell, and as a tie-break, straight-line distance.
        e = np.hypot(*(pts - self.targets[i]).T)
        # Off the traversable set (e.g. a start in a corner that noise made look tight): head
        # straight for the target; any finite geodesic value is lower than this.
        d = np.where(np.isfinite(d), d, _OFF_GRID + e)
        return np.where(ok, d + 1e-3 * e, np.inf) + np.where(d == 0, e, 0.0)

    def _move(self, step: int, x: np.ndarray, feasible: Feasibility) -> np.ndarray:
        assert self.targets is not None
        M = len(x)
        out = x.copy()
        sep2 = feasible.separation**2
        n_dir = 24
        th = 2.0 * math.pi * np.arange(n_dir) / n_dir
        ring = np.stack([np.cos(th), np.sin(th)], axis=1)
        for i in range(M):
            t = self.targets[i]
            d_t = float(np.hypot(*(t - x[i])))
            blocked = [j for j in range(M) if j != i and self._stall[j] > _STALLED and np.hypot(*(x[j] - x[i])) < _MAKE_WAY]
            if d_t < _MAKE_WAY and blocked:
                # Parked near its target next to a robot that cannot get past (a door): make way.
                pts = x[i] + self.max_step * ring
                ok = feasible.robot_ok(i, pts)
                others = np.concatenate([out[:i], x[i + 1 :]])
                d2 = np.sum((pts[:, None, :] - others[None, :, :]) ** 2, axis=2) if len(others) else np.full((len(pts), 1), np.inf)
                ok &= np.all(d2 >= sep2, axis=1)
                ok &= np.isfinite(self._phi(i, pts))
                if ok.any():
                    far = np.min(np.sum((pts[:, None, :] - x[blocked][None, :, :]) ** 2, axis=2), axis=1)
                    out[i] = pts[int(np.argmax(np.where(ok, far, -np.inf)))]
                continue
            if d_t < 1e-6:
                continue
            cand = [t[None]] if d_t <= self.max_step else []
            phi_here = float(self._phi(i, x[i][None])[0])
            if phi_here < self._best_d[i] - 0.05:
                self._best_d[i] = phi_here
                self._stall[i] = 0
            else:
                self._stall[i] += 1
            steps = [self.max_step, 0.5 * self.max_step, 0.25 * self.max_step]
            for s in steps:
                cand.append(x[i] + s * ring)
            pts = np.concatenate(cand)
            ok = feasible.robot_ok(i, pts)
            # Separation from decided robots' proposals and undecided robots' current positions.
            others = np.concatenate([out[:i], x[i + 1 :]])
            if len(others):
                d2 = np.sum((pts[:, None, :] - others[None, :, :]) ** 2, axis=2)
                ok &= np.all(d2 >= sep2, axis=1)
            if not ok.any():
                continue
            if self._stall[i] > 10:
                # No progress for a while: a random feasible sidestep, then try again.
                g = stream(self.mission.seed, "explore", robot=self.ids[i], step=step)
                idx = np.flatnonzero(ok)
                out[i] = pts[int(idx[g.integers(0, len(idx))])]
                self._stall[i] = 6
                continue
            score = self._phi(i, pts)
            score = np.where(ok, score, np.inf)
            k = int(np.argmin(score))
            if np.isfinite(score[k]) and score[k] < phi_here - 1e-9 or not np.isfinite(phi_here) and np.isfinite(score[k]):
                out[i] = pts[k]
            elif len(others):
                # Blocked by a robot: step aside (away from the nearest one) without losing
                # more than ``_YIELD`` metres of progress, so two robots facing each other pass.
                near = np.min(np.sum((pts[:, None, :] - others[None, :, :]) ** 2, axis=2), axis=1)
                here_near = float(np.min(np.sum((others - x[i]) ** 2, axis=1)))
                if here_near < (3.0 * feasible.separation + self.max_step) ** 2:
                    side = ok & (score < phi_here + _YIELD) & (near > here_near + 1e-9)
                    if side.any():
                        out[i] = pts[int(np.argmax(np.where(side, near, -np.inf)))]
        if not feasible(out[None])[0]:
            return x.copy()
        return out


def _en_route(now: float, arrive: np.ndarray, seen: np.ndarray, share: float) -> float:
    """Coverage (cells x steps) summed over a journey, until the last robot arrives.

    ``arrive``: the steps at which the travelling robots arrive, ascending;
    ``seen[n]``: what the team sees once the first n of them have arrived (those
    that stay where they are counted from the start), so ``seen[0]`` is what the
    staying robots see. Until a robot arrives it still sees ``share`` of its
    share of ``now``, what the whole team sees at the start: the travelling
    robots' share, now - seen[0], times ``share``, split evenly among them.
    With one robot travelling and share 1/2 this is T * (now + seen[0]) / 2.
    """
    n = len(arrive)
    if n == 0:
        return 0.0
    kept = share * max(0.0, now - float(seen[0]))
    steps = np.diff(np.concatenate([[0.0], arrive]))
    return float(np.sum(steps * (seen[:n] + kept * (n - np.arange(n)) / n)))


def _components(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """4-connected components of ``mask`` ((ny, nx) bool): labels (0 outside, 1..n) and the n sizes in cells."""
    ny, nx = mask.shape
    flat = mask.reshape(-1)
    labels = np.zeros(ny * nx, dtype=np.int32)
    sizes: list[int] = []
    for start in np.flatnonzero(flat).tolist():
        if labels[start]:
            continue
        n = len(sizes) + 1
        labels[start] = n
        stack, size = [start], 0
        while stack:
            c = stack.pop()
            size += 1
            y, xx = divmod(c, nx)
            for nb, ok in ((c - nx, y > 0), (c + nx, y < ny - 1), (c - 1, xx > 0), (c + 1, xx < nx - 1)):
                if ok and flat[nb] and not labels[nb]:
                    labels[nb] = n
                    stack.append(nb)
        sizes.append(size)
    return labels.reshape(ny, nx), np.array(sizes, dtype=np.int64)


def _cross(a: np.ndarray) -> np.ndarray:
    """4-neighbour dilation of ``a`` ((ny, nx) bool), so rays cannot slip between diagonal wall cells."""
    out = a.copy()
    out[1:] |= a[:-1]
    out[:-1] |= a[1:]
    out[:, 1:] |= a[:, :-1]
    out[:, :-1] |= a[:, 1:]
    return out

