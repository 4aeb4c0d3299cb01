"""Seeded random environments: offices, cluttered halls and irregular buildings.

``generate("office", 3)`` returns a :class:`Scenario`; ``generate_toml`` the
TOML text it was parsed from (the scenario is always the round trip of that
text through :func:`parse_scenario`, so a file written with ``swarm scenarios
--generate`` loads to the same scenario). Every draw comes from one numpy
Generator seeded from (family, seed); Python's salted ``hash()`` is never used,
so the same (family, seed) gives the same text on every machine and process.

Families:

``office``    a rectangular floor with a corridor and 3-6 rooms off it; walls
              are 0.2 m thick obstacles with 1.5 m door gaps (one or two per
              room, some rooms joined by a door in their party wall).
``hall``      a large hall with 10-25 boxes and shelves (some rotated), at least
              0.8 m from each other and from the walls.
``building``  an orthogonal outer boundary (L, U, T or random) with pillars and
              partial walls.

Each has a team of 4-8 robots with mixed ranges (2.5-6 m drawn, then scaled so
the disks' total area is 60-150 % of the free area), starting together near one
corner: >= 0.5 m apart, >= 0.3 m of clearance beyond the body radius, each
seeing every other one.

A draw is checked (free space one polygon, and still one polygon after
shrinking by the body radius plus a margin, so every door and gap is passable)
and, if it fails, redrawn from the same generator: the result stays a pure
function of (family, seed).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry import LineString, Point, Polygon, box

from swarm.domain.scenario import Scenario, parse_scenario

__all__ = ["FAMILIES", "check_environment", "families", "generate", "generate_toml"]

FAMILIES = ("office", "hall", "building")

RADIUS = 0.15  # robot body radius, metres (the scenario default)
WALL = 0.2  # wall thickness, metres
DOOR = 1.5  # door gap, metres
PASS_MARGIN = 0.1  # a robot passes a gap with this much room beyond its radius on each side
START_CLEARANCE = 0.3  # start clearance from walls beyond the body radius, metres
START_SPACING = 0.6  # lattice spacing of the start cluster, metres (>= 0.5 apart)
RANGE_DRAW = (2.5, 6.0)  # ranges drawn uniformly here, metres, then scaled
DISK_RATIO = (0.6, 1.5)  # target sum(pi r^2) / free area
RANGE_CLIP = (2.0, 8.0)  # after scaling, metres
_ATTEMPTS = 200

def families() -> tuple[str, ...]:
    """The environment families :func:`generate` knows."""
    return FAMILIES


def _rng(family: str, seed: int) -> np.random.Generator:
    word = int.from_bytes(hashlib.blake2b(f"environment/{family}".encode(), digest_size=8).digest(), "little")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([word, seed & 0xFFFFFFFFFFFFFFFF])))


# --- layouts: (boundary, obstacles, description) -------------------------------------

Layout = tuple[np.ndarray, list[np.ndarray], str]


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _hwall(x0: float, x1: float, y: float) -> np.ndarray:
    return _rect(x0, y - WALL / 2, x1, y + WALL / 2)


def _vwall(x: float, y0: float, y1: float) -> np.ndarray:
    return _rect(x - WALL / 2, y0, x + WALL / 2, y1)


def _wall_with_gaps(lo: float, hi: float, gaps: list[tuple[float, float]], make: Callable[[float, float], np.ndarray]) -> list[np.ndarray]:
    """Wall pieces covering [lo, hi] except the (sorted, disjoint) gaps."""
    pieces, at = [], lo
    for g0, g1 in sorted(gaps):
        if g0 - at > 1e-6:
            pieces.append(make(at, g0))
        at = g1
    if hi - at > 1e-6:
        pieces.append(make(at, hi))
    return pieces


def _split(rng: np.random.Generator, lo: float, hi: float, n: int, min_width: float) -> list[float]:
    """n - 1 cut points splitting [lo, hi] into n parts each at least min_width wide."""
    slack = (hi - lo) - n * min_width
    w = rng.dirichlet(np.full(n, 2.0)) * slack + min_width
    return list(lo + np.cumsum(w)[:-1])


def _office(rng: np.random.Generator) -> Layout:
    W, H = float(rng.uniform(18.0, 30.0)), float(rng.uniform(12.0, 20.0))
    cw = float(rng.uniform(1.8, 2.6))  # corridor width
    yc = float(rng.uniform(0.4, 0.6)) * H  # corridor centre line
    c0, c1 = yc - cw / 2, yc + cw / 2  # the two corridor walls' centre lines
    n = int(rng.integers(3, 7))
    n_top = int(rng.integers(1, n)) if n > 2 else 1
    sides = {"top": (n_top, c1, H), "bottom": (n - n_top, 0.0, c0)}
    obstacles: list[np.ndarray] = []
    for side, (k, y_lo, y_hi) in sides.items():
        if k == 0:
            continue
        cuts = _split(rng, 0.0, W, k, min_width=3.5)
        edges = [0.0, *cuts, W]
        wall_y = c1 if side == "top" else c0
        gaps: list[tuple[float, float]] = []
        for a, b in zip(edges[:-1], edges[1:]):
            doors = 2 if (b - a) > 2 * DOOR + 2.0 and rng.random() < 0.35 else 1
            lo, hi = a + WALL / 2 + 0.3, b - WALL / 2 - 0.3 - DOOR
            if doors == 1:
                g = float(rng.uniform(lo, hi))
                gaps.append((g, g + DOOR))
            else:
                mid = 0.5 * (a + b)
                g1 = float(rng.uniform(lo, mid - DOOR - 0.2))
                g2 = float(rng.uniform(mid + 0.2, hi))
                gaps += [(g1, g1 + DOOR), (g2, g2 + DOOR)]
        obstacles += _wall_with_gaps(0.0, W, gaps, lambda s, e, y=wall_y: _hwall(s, e, y))  # type: ignore[misc]
        for x in cuts:
            # Party wall from the corridor wall to the outer wall, sometimes with a door.
            if rng.random() < 0.35 and (y_hi - y_lo) > DOOR + 1.4:
                g = float(rng.uniform(y_lo + 0.5, y_hi - 0.5 - DOOR))
                obstacles += _wall_with_gaps(y_lo, y_hi, [(g, g + DOOR)], lambda s, e, x=x: _vwall(x, s, e))  # type: ignore[misc]
            else:
                obstacles.append(_vwall(x, y_lo, y_hi))
    # A few desks and cabinets in the rooms, away from the walls.
    desks = int(rng.integers(0, 4))
    for _ in range(desks):
        w, h = float(rng.uniform(0.8, 2.0)), float(rng.uniform(0.6, 1.2))
        if rng.random() < 0.5:
            w, h = h, w
        x, y = float(rng.uniform(1.2, W - 1.2 - w)), float(rng.uniform(1.2, H - 1.2 - h))
        d = box(x, y, x + w, y + h)
        if any(Polygon(o).distance(d) < 1.0 for o in obstacles) or (c0 - 1.2 < y + h and y < c1 + 1.2):
            continue
        obstacles.append(_rect(x, y, x + w, y + h))
    text = f"{W:.1f} m x {H:.1f} m office floor, corridor {cw:.1f} m wide, {n} rooms"
    return _rect(0.0, 0.0, W, H), obstacles, text


def _placed_boxes(
    rng: np.random.Generator, region: Polygon, count: int, *, gap: float, keep_clear: Polygon, shapes: Callable[[], tuple[float, float]], rotate: float
) -> list[np.ndarray]:
    """Up to ``count`` rectangles inside ``region``, each ``gap`` from the others, the walls and ``keep_clear``."""
    placed: list[Polygon] = []
    inner = region.buffer(-gap)
    xmin, ymin, xmax, ymax = region.bounds
    for _ in range(count * 40):
        if len(placed) >= count:
            break
        w, h = shapes()
        cx, cy = float(rng.uniform(xmin, xmax)), float(rng.uniform(ymin, ymax))
        angle = float(rng.uniform(0.0, 180.0)) if rng.random() < rotate else float(rng.choice([0.0, 90.0]))
        b = shapely.affinity.rotate(box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2), angle, origin=(cx, cy))
        if not inner.contains(b) or b.distance(keep_clear) < gap:
            continue
        if any(b.distance(p) < gap for p in placed):
            continue
        placed.append(b)
    return [np.asarray(p.exterior.coords)[:-1] for p in placed]


def _shelf_or_box(rng: np.random.Generator) -> Callable[[], tuple[float, float]]:
    def draw() -> tuple[float, float]:
        if rng.random() < 0.4:  # shelf: long and thin
            return float(rng.uniform(2.0, 6.0)), float(rng.uniform(0.5, 1.0))
        return float(rng.uniform(0.8, 2.8)), float(rng.uniform(0.8, 2.8))

    return draw


def _hall(rng: np.random.Generator) -> Layout:
    W = float(rng.uniform(20.0, 30.0))
    H = float(np.clip(W * rng.uniform(0.75, 1.25), 20.0, 30.0))
    n = int(rng.integers(10, 26))
    boundary = _rect(0.0, 0.0, W, H)
    corners = [Point(0, 0), Point(W, 0), Point(W, H), Point(0, H)]
    clear = shapely.union_all([c.buffer(3.0) for c in corners])  # every corner can host the start cluster
    obstacles = _placed_boxes(rng, Polygon(boundary), n, gap=0.9, keep_clear=clear, shapes=_shelf_or_box(rng), rotate=0.3)
    return boundary, obstacles, f"{W:.1f} m x {H:.1f} m hall, {len(obstacles)} boxes and shelves"


def _orthogonal(rng: np.random.Generator) -> tuple[Polygon, str]:
    kind = str(rng.choice(["L", "U", "T", "random"]))
    W, H = float(rng.uniform(20.0, 30.0)), float(rng.uniform(16.0, 26.0))
    if kind == "L":
        a, b = float(rng.uniform(0.35, 0.6)) * W, float(rng.uniform(0.35, 0.6)) * H
        shape = box(0, 0, W, H).difference(box(a, b, W, H))
    elif kind == "U":
        a0 = float(rng.uniform(0.28, 0.4)) * W
        a1 = W - float(rng.uniform(0.28, 0.4)) * W
        b = float(rng.uniform(0.3, 0.55)) * H
        shape = box(0, 0, W, H).difference(box(a0, b, a1, H))
    elif kind == "T":
        bar = float(rng.uniform(0.3, 0.45)) * H
        s0 = float(rng.uniform(0.25, 0.4)) * W
        s1 = W - float(rng.uniform(0.25, 0.4)) * W
        shape = box(0, H - bar, W, H).union(box(s0, 0, s1, H - bar))
    else:
        nx, ny = 4, 3
        cw, ch = W / nx, H / ny
        cells = {(int(rng.integers(0, nx)), int(rng.integers(0, ny)))}
        target = int(rng.integers(6, 10))
        while len(cells) < target:
            i, j = list(cells)[int(rng.integers(0, len(cells)))]
            di, dj = [(1, 0), (-1, 0), (0, 1), (0, -1)][int(rng.integers(0, 4))]
            if 0 <= i + di < nx and 0 <= j + dj < ny:
                cells.add((i + di, j + dj))
        shape = shapely.union_all([box(i * cw, j * ch, (i + 1) * cw, (j + 1) * ch) for i, j in sorted(cells)])
    shape = shapely.simplify(shape, 1e-9)
    return shape, kind


def _building(rng: np.random.Generator) -> Layout:
    shape, kind = _orthogonal(rng)
    if shape.geom_type != "Polygon" or len(shape.interiors) > 0 or shape.area > 0.99 * shape.envelope.area:
        return np.zeros((0, 2)), [], "rejected"
    boundary = np.asarray(shape.exterior.coords)[:-1]
    pillars = int(rng.integers(2, 7))
    walls = int(rng.integers(1, 4))
    corners = shapely.union_all([Point(p).buffer(3.0) for p in boundary])
    obstacles = _placed_boxes(
        rng, shape, pillars, gap=1.0, keep_clear=corners, shapes=lambda: (float(rng.uniform(0.4, 0.9)),) * 2, rotate=0.0
    )
    # Partial walls: from a point on the outer wall, perpendicular to it, into the room.
    ext = shape.exterior
    taken = [Polygon(o) for o in obstacles]
    for _ in range(walls * 30):
        if walls == 0:
            break
        s = float(rng.uniform(0.0, ext.length))
        p = ext.interpolate(s)
        q = ext.interpolate(s + 1e-3)
        tx, ty = (q.x - p.x) / 1e-3, (q.y - p.y) / 1e-3
        nx_, ny_ = -ty, tx  # boundary is counter-clockwise after orient: the normal points inside
        length = float(rng.uniform(2.0, 6.0))
        if not shape.contains(Point(p.x + 0.5 * nx_, p.y + 0.5 * ny_)):
            nx_, ny_ = -nx_, -ny_
        x0, y0 = round(p.x, 3), round(p.y, 3)
        x1, y1 = x0 + length * nx_, y0 + length * ny_
        seg = LineString([(x0, y0), (x1, y1)])
        wall = seg.buffer(WALL / 2, cap_style="flat")
        end = Point(x1, y1)
        if not shape.buffer(1e-9).contains(wall) or end.distance(ext) < 1.5 or wall.distance(corners) < 0.5:
            continue
        if any(wall.distance(t) < 1.2 for t in taken):
            continue
        taken.append(wall)
        obstacles.append(np.asarray(shapely.geometry.polygon.orient(wall).exterior.coords)[:-1])
        walls -= 1
    return boundary, obstacles, f"{kind}-shaped building, {len(obstacles)} pillars and partial walls"


_LAYOUTS: dict[str, Callable[[np.random.Generator], Layout]] = {"office": _office, "hall": _hall, "building": _building}


# --- checks, team, text --------------------------------------------------------------


def _free(boundary: np.ndarray, obstacles: list[np.ndarray]) -> shapely.Geometry:
    holes = shapely.union_all([Polygon(o) for o in obstacles]) if obstacles else Polygon()
    return Polygon(boundary).difference(holes)


def check_environment(boundary: np.ndarray, obstacles: list[np.ndarray] | tuple[np.ndarray, ...], *, radius: float = RADIUS) -> list[str]:
    """Problems with an environment (empty if fine): free space one polygon, passable for a robot."""
    free = _free(np.asarray(boundary), list(obstacles))
    problems = []
    if free.geom_type != "Polygon":
        problems.append(f"free space is {free.geom_type} with {len(getattr(free, 'geoms', []))} parts, not one polygon")
    shrunk = free.buffer(-(radius + PASS_MARGIN))
    if shrunk.geom_type != "Polygon":
        parts = sorted((g.area for g in getattr(shrunk, "geoms", [])), reverse=True)
        problems.append(f"a robot of radius {radius} (+{PASS_MARGIN} m margin) cannot reach every part: pieces of area {parts}")
    return problems


def _team(rng: np.random.Generator, boundary: np.ndarray, obstacles: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
    """(starts (M, 2), ranges (M,)) near a random corner, or None if no cluster fits."""
    free = _free(boundary, obstacles)
    area = free.area
    m = int(rng.integers(4, 9))
    ranges = rng.uniform(*RANGE_DRAW, size=m)
    ratio = float(rng.uniform(*DISK_RATIO))
    ranges = np.clip(ranges * math.sqrt(ratio * area / float(np.sum(np.pi * ranges**2))), *RANGE_CLIP)
    ranges = np.round(ranges, 2)
    r_min = float(ranges.min())

    # Convex corners of the boundary are where a team is dropped off.
    ring = boundary
    prev, nxt = np.roll(ring, 1, axis=0), np.roll(ring, -1, axis=0)
    cross = (ring[:, 0] - prev[:, 0]) * (nxt[:, 1] - ring[:, 1]) - (ring[:, 1] - prev[:, 1]) * (nxt[:, 0] - ring[:, 0])
    ccw = Polygon(boundary).exterior.is_ccw
    convex = np.flatnonzero(cross > 0 if ccw else cross < 0)
    order = rng.permutation(convex)
    shapely.prepare(free)
    edge = free.boundary
    for k in order:
        corner = ring[k]
        g = np.arange(-4.0, 4.0 + 1e-9, START_SPACING)
        grid = corner + np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2) + START_SPACING / 2
        pts = shapely.points(grid)
        ok = shapely.contains(free, pts) & (shapely.distance(edge, pts) >= RADIUS + START_CLEARANCE)
        cand = grid[ok]
        cand = cand[np.argsort(np.hypot(*(cand - corner).T), kind="stable")]
        chosen: list[np.ndarray] = []
        for c in cand:
            if all(math.dist(c, q) < r_min and free.covers(LineString([c, q])) for q in chosen):
                chosen.append(c)
                if len(chosen) == m:
                    return np.round(np.array(chosen), 3), ranges
    return None


def _fmt(p: np.ndarray) -> str:
    return f"[{p[0]:.3f}, {p[1]:.3f}]"


def _toml(family: str, seed: int, boundary: np.ndarray, obstacles: list[np.ndarray], starts: np.ndarray, ranges: np.ndarray, text: str) -> str:
    lines = [
        f"# Generated by swarm.app.generate: family {family!r}, seed {seed}. {text}; {len(ranges)} robots.",
        f'name = "{family}{seed}"',
        f"seed = {seed}",
        "",
        "[environment]",
        "boundary = [" + ", ".join(_fmt(p) for p in boundary) + "]",
        "obstacles = [",
    ]
    lines += ["  [" + ", ".join(_fmt(p) for p in o) + "]," for o in obstacles]
    lines.append("]")
    for i, (s, r) in enumerate(zip(starts, ranges)):
        lines += ["", "[[robots]]", f'id = "r{i + 1}"', f"start = {_fmt(s)}", f"range = {r:.2f}"]
    return "\n".join(lines) + "\n"


def _rounded(a: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(a, dtype=float), 3) + 0.0  # + 0.0 turns -0.0 into 0.0


def generate_toml(family: str, seed: int) -> str:
    """The TOML text of environment ``seed`` of ``family`` (deterministic)."""
    if family not in _LAYOUTS:
        raise ValueError(f"unknown environment family {family!r}; known: {', '.join(FAMILIES)}")
    rng = _rng(family, seed)
    for _ in range(_ATTEMPTS):
        boundary, obstacles, text = _LAYOUTS[family](rng)
        if len(boundary) < 3:
            continue
        boundary = _rounded(boundary)
        if not Polygon(boundary).exterior.is_ccw:
            boundary = boundary[::-1]
        obstacles = [_rounded(o) for o in obstacles]
        if check_environment(boundary, obstacles):
            continue
        team = _team(rng, boundary, obstacles)
        if team is None:
            continue
        return _toml(family, seed, boundary, obstacles, *team, text)
    raise RuntimeError(f"no valid {family} environment in {_ATTEMPTS} draws for seed {seed}")


def generate(family: str, seed: int) -> Scenario:
    """Environment ``seed`` of ``family`` as a scenario (the round trip of :func:`generate_toml`)."""
    return parse_scenario(generate_toml(family, seed), source=f"generated:{family}/{seed}", default_name=f"{family}{seed}")
