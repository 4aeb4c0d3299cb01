"""The compiled union area (``_kernels.c``) against shapely's union, and its fallbacks.

J is the union's area over the free area, so the kernel must agree with an
exact union to rounding on every input a robot can send: sensor polygons of
the built-in scenarios (with and without noise, with and without the robots'
positions as centres), and the degenerate cases a sweep over boundaries gets
wrong first: shared walls, identical polygons, edges on a grid, nesting,
clockwise rings. A polygon that crosses itself or a coordinate that is not
finite must not be trusted to the kernel.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from swarm.domain._kernels import union_area as kernel_union_area
from swarm.domain.geometry import union_area, visibility_polygon
from swarm.domain.scenario import builtin_names, load_scenario, parse_scenario

REL = 1e-12


def shapely_area(polygons: list[np.ndarray]) -> float:
    geoms = [Polygon(p) for p in polygons if len(p) >= 3]
    geoms = [g if g.is_valid else shapely.make_valid(g) for g in geoms]
    return float(shapely.union_all(geoms).area) if geoms else 0.0


def kernel(polygons: list[np.ndarray], centres: np.ndarray | None = None) -> float:
    rings = [np.ascontiguousarray(p, dtype=float).reshape(-1, 2) for p in polygons]
    offsets = np.concatenate([[0], np.cumsum([len(r) for r in rings])]).astype(np.int64)
    packed = np.concatenate([*rings, np.empty((0, 2))])
    if centres is None:
        return kernel_union_area(packed, offsets)
    return kernel_union_area(packed, offsets, np.ascontiguousarray(centres, dtype=float))


def agree(polygons: list[np.ndarray], centres: np.ndarray | None = None) -> None:
    want = shapely_area(polygons)
    got = kernel(polygons, centres)
    assert got == pytest.approx(want, rel=REL, abs=1e-9), (got, want)


def square(x: float, y: float, s: float = 1.0) -> np.ndarray:
    return np.array([[x, y], [x + s, y], [x + s, y + s], [x, y + s]], dtype=float)


def star(rng: np.random.Generator, centre: np.ndarray, n: int, r0: float, r1: float) -> np.ndarray:
    """A random polygon star-shaped about centre: n vertices at increasing angles."""
    a = 2.0 * math.pi * (np.arange(n) + 0.9 * rng.random(n)) / n  # one turn, so the centre is inside
    r = rng.uniform(r0, r1, n)
    return centre + np.c_[r * np.cos(a), r * np.sin(a)]


@pytest.mark.parametrize("name", builtin_names())
@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_sensor_polygons_of_the_builtins(name: str, noise: float) -> None:
    sc = load_scenario(name)
    world = sc.world()
    rng = np.random.default_rng(7)
    lo, hi = world.free.bounds[:2], world.free.bounds[2:]
    fallbacks = 0
    for trial in range(12):
        m = int(rng.integers(2, 12))
        pts = []
        while len(pts) < m:
            p = rng.uniform(lo, hi)
            if world.contains(p[None])[0]:
                pts.append(p)
        x = np.array(pts)
        if trial % 3 == 0:
            x[1] = x[0]  # two robots at the same place: identical polygons
        polys = []
        reported = []
        for p in x:
            poly = visibility_polygon(world, p, float(rng.uniform(1.0, 8.0)))
            offset = noise * rng.standard_normal(2)
            if noise and len(poly):  # as SimSensor: radial range noise, then placed at the noisy pose
                rel = poly - p
                rho = np.hypot(rel[:, 0], rel[:, 1])
                scale = np.maximum(rho + noise * rng.standard_normal(len(poly)), 0.0) / np.where(rho > 0, rho, 1.0)
                poly = p + rel * scale[:, None]
            polys.append(poly + offset)
            reported.append(p + offset)
        want = shapely_area(polys)
        assert union_area(polys, np.array(reported)) == pytest.approx(want, rel=REL, abs=1e-9)
        assert union_area(polys) == pytest.approx(want, rel=REL, abs=1e-9)
        if not noise:
            agree(polys, np.array(reported))  # noiseless sensor polygons never need shapely
        fallbacks += kernel(polys, np.array(reported)) < 0
    # Range noise can push a shadow edge's near end past its far end, so that the
    # polygon doubles back on itself: shapely's make_valid then decides, rarely.
    assert fallbacks <= 2


def test_shared_walls_and_edges_on_a_grid() -> None:
    """Unit squares on an integer grid: every edge is shared, collinear or meets a vertex."""
    rng = np.random.default_rng(3)
    for _ in range(40):
        cells = {(int(a), int(b)) for a, b in rng.integers(0, 6, size=(int(rng.integers(1, 25)), 2))}
        polys = [square(a, b) for a, b in sorted(cells)]
        polys += [square(a + 0.5, b, 1.0) for a, b in sorted(cells)[:3]]  # half-overlaps along shared lines
        polys += [square(a, b, 2.0) for a, b in sorted(cells)[-2:]]  # larger ones over their edges
        agree(polys)


def test_identical_nested_and_clockwise_polygons() -> None:
    big, small = square(0, 0, 4), square(1, 1, 1)
    assert kernel([big, big, big]) == pytest.approx(16.0, rel=REL)
    assert kernel([small, big]) == pytest.approx(16.0, rel=REL)
    assert kernel([big[::-1], square(2, 2, 4)[::-1]]) == pytest.approx(28.0, rel=REL)
    assert kernel([square(0, 0), square(1, 0)]) == pytest.approx(2.0, rel=REL)  # edge to edge, opposite directions
    assert kernel([square(0, 0), square(1, 0.5)]) == pytest.approx(2.0, rel=REL)
    assert kernel([square(0, 0), square(1, 1)]) == pytest.approx(2.0, rel=REL)  # corner to corner
    assert kernel([]) == 0.0
    assert kernel([np.empty((0, 2)), np.array([[0.0, 0.0], [1.0, 1.0]]), big]) == pytest.approx(16.0, rel=REL)


def test_random_star_shaped_polygons_with_and_without_centres() -> None:
    rng = np.random.default_rng(11)
    for _ in range(60):
        m = int(rng.integers(1, 30))
        centres = rng.uniform(0, 20, size=(m, 2))
        polys = [star(rng, c, int(rng.integers(3, 80)), 0.5, 6.0) for c in centres]
        polys = [p if rng.random() < 0.5 else p[::-1] for p in polys]  # either orientation
        agree(polys, centres)
        agree(polys)
        agree(polys, rng.uniform(0, 20, size=(m, 2)))  # wrong centres: only slower


def test_a_polygon_that_crosses_itself_or_is_not_finite_is_left_to_shapely() -> None:
    bowtie = np.array([[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 2.0]])
    spike = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [2.0, 3.0], [2.0, 1.0], [0.0, 2.0]])
    assert kernel([square(5, 5), bowtie]) == -1.0
    assert kernel([spike]) == -1.0
    assert kernel([np.array([[0.0, 0.0], [1.0, math.nan], [1.0, 1.0]])]) == -1.0
    # and the public function answers them as shapely does
    for polys in ([square(5, 5), bowtie], [spike, square(1, 0)]):
        assert union_area(polys) == pytest.approx(shapely_area(polys), rel=REL)


def test_bad_offsets_are_refused() -> None:
    ring = square(0, 0)
    with pytest.raises(ValueError, match="offsets"):
        kernel_union_area(ring, np.array([0, 5], dtype=np.int64))
    with pytest.raises(ValueError, match="offsets"):
        kernel_union_area(np.concatenate([ring, ring]), np.array([0, 6, 2 + 6 - 6], dtype=np.int64))
    with pytest.raises(ValueError, match="centres"):
        kernel_union_area(ring, np.array([0, 4], dtype=np.int64), np.zeros(4))


def test_shapely_inputs_and_centres_give_the_same_area() -> None:
    rng = np.random.default_rng(5)
    centres = rng.uniform(0, 10, size=(8, 2))
    polys = [star(rng, c, 40, 1.0, 3.0) for c in centres]
    a = union_area(polys)
    assert union_area(polys, centres) == a  # the centres only skip a test, bit for bit
    assert union_area([Polygon(p) for p in polys]) == pytest.approx(a, rel=REL)


def comb(x: float, y: float, teeth: int, w: float = 0.3, h: float = 2.0) -> np.ndarray:
    """A simple polygon that is star-shaped about no point: a bar with teeth pointing up."""
    pts = [(x, y), (x + 2 * w * teeth, y)]
    for t in reversed(range(teeth)):
        x0 = x + 2 * w * t  # tooth t spans x0 + w .. x0 + 2w
        pts += [(x0 + 2 * w, y + h), (x0 + w, y + h), (x0 + w, y + 0.5), (x0, y + 0.5)]
    return np.array(pts, dtype=float)


def test_simple_polygons_that_are_not_star_shaped() -> None:
    rng = np.random.default_rng(2)
    for _ in range(30):
        polys = [comb(*rng.uniform(0, 6, 2), int(rng.integers(2, 7))) for _ in range(int(rng.integers(1, 8)))]
        for p in polys:
            assert Polygon(p).is_valid
        polys += [star(rng, c, 30, 0.5, 3.0) for c in rng.uniform(0, 8, size=(3, 2))]
        assert kernel(polys) >= 0.0  # simple: the kernel takes them
        agree(polys)


def test_own_share_is_the_part_no_other_polygon_covers() -> None:
    from swarm.domain.geometry import own_share

    rng = np.random.default_rng(9)
    for _ in range(20):
        centres = rng.uniform(0, 10, size=(6, 2))
        polys = [star(rng, c, 50, 1.0, 4.0) for c in centres]
        want = Polygon(polys[0]).difference(shapely.union_all([Polygon(p) for p in polys[1:]])).area
        assert own_share(polys[0], polys[1:]) == pytest.approx(want, rel=1e-9, abs=1e-9)
        assert own_share(polys[0], polys[1:], centres[0], centres[1:]) == pytest.approx(want, rel=1e-9, abs=1e-9)
    assert own_share(polys[0], [polys[0]]) == 0.0  # covered whole: never a rounding below zero


def test_a_packed_team_seeing_the_same_walls() -> None:
    """64 robots on a 1.2 m grid in a corner, range 6 m: every polygon meets every other,
    and the walls and box sides near the corner are seen by dozens of robots at once
    (collinear edges of many rings on the same wall, the case that once made the
    kernel 20 times slower than shapely)."""
    boxes = [(11.0, 2.0, 3.0, 1.5), (3.0, 11.5, 2.0, 2.0), (12.5, 12.0, 4.0, 1.0)]
    toml = ["[environment]", "boundary = [[0,0],[30,0],[30,30],[0,30]]", "obstacles = ["]
    toml += [f"  [[{x},{y}],[{x + w},{y}],[{x + w},{y + h}],[{x},{y + h}]]," for x, y, w, h in boxes]
    toml.append("]")
    for i in range(64):
        toml += ["[[robots]]", f"start = [{1.0 + 1.2 * (i % 8):.2f}, {1.0 + 1.2 * (i // 8):.2f}]", "range = 6.0"]
    sc = parse_scenario("\n".join(toml) + "\n", source="packed", default_name="packed")
    world = sc.world()
    polys = [visibility_polygon(world, p, 6.0) for p in sc.starts]
    agree(polys, sc.starts)
    agree(polys[::3], sc.starts[::3])
