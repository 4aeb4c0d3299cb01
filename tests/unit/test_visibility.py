"""``visibility_polygon`` against an independent set-algebra reference.

The reference (``reference.visibility_reference``) is disk ∩ free space minus
the shadow cast behind every edge, all in shapely; it never calls
``swarm.domain.geometry``. The sweep draws arcs with chords at most ``ARC_STEP``
apart (relative area error about 5e-5), so agreement is asserted to 1e-4 of
the visible area. Several cases also have a closed-form area, which checks the
reference itself.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from reference import free_space, visibility_reference
from swarm.domain.geometry import World, visibility_polygon
from swarm.domain.scenario import builtin_names, load_scenario

REL_TOL = 1e-4


def box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


ROOM = box(0, 0, 20, 20)
L_BLOCK = np.array([[5, 4], [9, 4], [9, 5], [6, 5], [6, 8], [5, 8]], dtype=float)  # reflex corner at (6, 5)
DIAMOND = np.array([[10, 6], [14, 10], [10, 14], [6, 10]], dtype=float)  # a square rotated 45 degrees
L_HALL = np.array([[0, 0], [20, 0], [20, 8], [8, 8], [8, 20], [0, 20]], dtype=float)  # reflex corner at (8, 8)
U_HALL = np.array([[0, 0], [12, 0], [12, 10], [8, 10], [8, 3], [4, 3], [4, 10], [0, 10]], dtype=float)


@dataclass(frozen=True)
class Case:
    boundary: np.ndarray
    obstacles: tuple[np.ndarray, ...]
    p: tuple[float, float]
    r: float
    area: float | None = None  # closed form, when there is one
    simple: bool = True  # False: the visible set is not one simple polygon


def scenario_case(name: str, p: tuple[float, float], r: float) -> Case:
    sc = load_scenario(name)
    return Case(sc.boundary, sc.obstacles, p, r)


def _range_to(p: tuple[float, float], vertex: tuple[float, float]) -> float:
    """A range that puts ``vertex`` on the circle up to rounding, as a robot computing it would."""
    return float(np.hypot(vertex[0] - p[0], vertex[1] - p[1]))


def _nearly_tangent() -> Case:
    # An edge 1e-15 inside the circle (its crossings are lost to rounding), and two small
    # boxes whose corners put a critical direction on each side, so the middle ray of
    # the interval between them is the tangent direction itself.
    p, r = (10.3, 10.1), 2.7
    y = p[1] + r - 1e-15
    c, s = math.cos(math.radians(80)), math.sin(math.radians(80))
    left = box(p[0] - 2 * c - 0.1, p[1] + 2 * s, p[0] - 2 * c, p[1] + 2 * s + 0.1)
    right = box(p[0] + 2 * c, p[1] + 2 * s, p[0] + 2 * c + 0.1, p[1] + 2 * s + 0.1)
    return Case(ROOM, (box(p[0] - 7, y, p[0] + 7, y + 1), left, right), p, r)


ROW = (box(4, 3, 6, 5), box(8, 3, 10, 5), box(12, 3, 14, 5))  # tops on the line y = 5
P4 = (17.93499601551296, 3.690863809104872)
P5 = (10.416255625573692, 4.346118504321705)

CASES = [
    # Several edges collinear with the robot.
    pytest.param(Case(ROOM, ROW, (1, 5), 12.0), id="collinear-with-row-of-box-tops"),
    pytest.param(Case(ROOM, ROW, (3, 5), 6.0), id="collinear-with-box-tops-circle-cuts-row"),
    pytest.param(Case(ROOM, ROW, (7, 5), 6.0), id="collinear-between-boxes-on-top-line"),
    pytest.param(Case(ROOM, ROW + (box(4, 7, 6, 9),), (6, 6), 5.0), id="collinear-with-box-sides-above-and-below"),
    # Robot exactly on an edge.
    pytest.param(Case(ROOM, (box(4, 4, 6, 6),), (5, 6), 3.0, area=math.pi * 9 / 2), id="on-obstacle-edge"),
    pytest.param(Case(ROOM, (DIAMOND,), (12, 8), 3.0, area=math.pi * 9 / 2), id="on-rotated-obstacle-edge"),
    pytest.param(Case(ROOM, (), (10, 0), 3.0, area=math.pi * 9 / 2), id="on-boundary-edge"),
    pytest.param(Case(ROOM, ROW, (9, 5), 3.0), id="on-box-top-collinear-with-neighbours"),
    # Robot exactly at a corner.
    pytest.param(Case(ROOM, (box(4, 4, 6, 6),), (6, 6), 3.0, area=math.pi * 9 * 3 / 4), id="at-convex-obstacle-corner"),
    pytest.param(Case(ROOM, (L_BLOCK,), (6, 5), 4.0, area=math.pi * 16 / 4), id="at-reflex-corner-of-L-obstacle"),
    pytest.param(Case(ROOM, (L_BLOCK,), (9, 5), 4.0), id="at-convex-corner-of-L-obstacle"),
    pytest.param(Case(ROOM, (DIAMOND,), (14, 10), 3.0), id="at-rotated-obstacle-corner"),
    pytest.param(Case(ROOM, (), (0, 0), 3.0, area=math.pi * 9 / 4), id="at-boundary-corner"),
    pytest.param(Case(L_HALL, (), (8, 8), 5.0, area=math.pi * 25 * 3 / 4), id="at-reflex-corner-of-L-boundary"),
    # Vertices exactly behind the robot (direction +-pi), and on the other axis directions.
    pytest.param(Case(ROOM, (box(7, 9, 8, 10),), (10, 10), 5.0), id="vertex-behind-top-right"),
    pytest.param(Case(ROOM, (box(7, 10, 8, 11),), (10, 10), 5.0), id="vertex-behind-bottom-right"),
    pytest.param(Case(ROOM, (box(7, 9, 8, 11),), (10, 10), 5.0), id="edge-crossing-behind"),
    pytest.param(Case(ROOM, (box(6, 9, 8, 10),), (10, 10), 5.0), id="edge-collinear-behind"),
    pytest.param(
        Case(ROOM, (box(7, 9.5, 8, 10.5), box(12, 9.5, 13, 10.5), box(9.5, 12, 10.5, 13), box(9.5, 7, 10.5, 8)), (10, 10), 4.0),
        id="edges-crossing-all-four-axis-directions",
    ),
    pytest.param(Case(ROOM, (box(7, 10, 8, 11), box(7, 9, 8, 10)), (10, 10), 5.0), id="touching-boxes-seam-behind"),
    # Touching obstacles.
    pytest.param(Case(ROOM, (box(4, 4, 6, 6), box(6, 4, 8, 6)), (6, 8), 5.0), id="shared-edge-view-along-seam"),
    pytest.param(
        Case(ROOM, (box(4, 4, 6, 6), box(6, 4, 8, 6)), (6, 6), 3.0, area=math.pi * 9 / 2), id="shared-edge-robot-at-seam"
    ),
    pytest.param(Case(ROOM, (box(4, 4, 6, 6), box(6, 6, 8, 8)), (4, 8), 5.0), id="shared-corner-view-through-it"),
    pytest.param(Case(ROOM, (box(4, 4, 6, 6), box(6, 6, 8, 8)), (3, 7), 6.0), id="shared-corner-view-beside-it"),
    # Two quarter disks that meet only at the robot: no simple ring is that set.
    pytest.param(
        Case(ROOM, (box(4, 4, 6, 6), box(6, 6, 8, 8)), (6, 6), 3.0, area=math.pi * 9 / 2, simple=False),
        id="shared-corner-robot-at-touch-point",
    ),
    pytest.param(Case(ROOM, (box(4, 4, 6, 6), box(6, 4, 8, 6), box(5, 6, 7, 7)), (3, 9), 8.0), id="three-touching-boxes"),
    # Range circle tangent to an edge or through a vertex.
    pytest.param(Case(ROOM, (box(8, 13, 12, 14),), (10, 10), 3.0, area=math.pi * 9), id="edge-tangent-outside"),
    pytest.param(Case(ROOM, (box(9, 12, 11, 13),), (10, 10), 3.0), id="edge-tangent-inside"),
    pytest.param(Case(ROOM, (box(12, 2, 13, 7),), (17, 5), 5.0), id="vertex-on-circle-exact-3-4-5"),
    pytest.param(Case(ROOM, (np.array([[13, 10], [11.5, 11], [11.5, 9]], dtype=float),), (10, 10), 3.0), id="triangle-vertex-on-circle"),
    pytest.param(scenario_case("obstacles4", P4, _range_to(P4, (13, 2))), id="vertex-on-circle-rounded-obstacles4"),
    pytest.param(scenario_case("obstacles5", P5, _range_to(P5, (15, 13))), id="vertex-on-circle-rounded-obstacles5"),
    pytest.param(_nearly_tangent(), id="nearly-tangent-edge-between-symmetric-vertices"),
    # Non-convex boundaries.
    pytest.param(Case(L_HALL, (), (4, 4), 30.0, area=Polygon(L_HALL).area), id="L-boundary-sees-all-from-corner-square"),
    pytest.param(Case(L_HALL, (), (14, 4), 9.0), id="L-boundary-arm"),
    pytest.param(Case(L_HALL, ((box(3, 3, 5, 5)),), (10, 6), 12.0), id="L-boundary-with-obstacle"),
    pytest.param(Case(U_HALL, (), (2, 8), 15.0), id="U-boundary-from-arm"),
    pytest.param(Case(U_HALL, (), (6, 2), 15.0), id="U-boundary-from-base"),
    pytest.param(Case(U_HALL, (), (8, 3), 15.0), id="U-boundary-at-reflex-corner"),
    pytest.param(Case(U_HALL, (), (6, 1.5), 4.0), id="U-boundary-short-range"),
    # A robot a rounding error from a wall or vertex (each broke the sweep once).
    pytest.param(Case(box(0, 0, 10, 10), (), (6.81607000936324, 9.999), 3.5), id="grazing-wall-towards-corner"),
    pytest.param(Case(ROOM, (L_BLOCK,), (6.00001, 6.5), 6.0), id="grazing-L-edge-towards-vertex"),
    pytest.param(Case(ROOM, (box(4, 4, 8, 6),), (8 + 1.5e-13, 6 - 2e-12), 5.0), id="2e-12-from-corner"),
    pytest.param(Case(ROOM, (L_BLOCK,), (6 + 5e-9, 8 - 2e-8), 6.0), id="5e-9-off-edge-2e-8-from-vertex"),
    pytest.param(scenario_case("obstacles5", (7.0, 3.99999999999), 4.0), id="on-edge-1e-11-from-corner"),
    pytest.param(scenario_case("obstacles4", (8.0, 13.00000000001), 6.0), id="1e-11-off-edge-at-corner"),
]


def shape(vertices: np.ndarray) -> shapely.Geometry:
    poly = Polygon(vertices) if len(vertices) >= 3 else Polygon()
    return poly if poly.is_valid else shapely.make_valid(poly)


def rel_error(got: shapely.Geometry, want: shapely.Geometry) -> float:
    return float(got.symmetric_difference(want).area / want.area)


@pytest.mark.parametrize("case", CASES)
def test_matches_reference(case: Case) -> None:
    world = World(case.boundary, case.obstacles)
    vertices = visibility_polygon(world, case.p, case.r)
    want = visibility_reference(case.boundary, case.obstacles, case.p, case.r)
    assert want.area > 0.0
    if case.simple:
        poly = Polygon(vertices)
        assert poly.is_valid, shapely.is_valid_reason(poly)
    assert rel_error(shape(vertices), want) < REL_TOL
    if case.area is not None:
        assert shape(vertices).area == pytest.approx(case.area, rel=REL_TOL)
        assert want.area == pytest.approx(case.area, rel=REL_TOL)


@pytest.mark.parametrize(
    ("boundary", "obstacles", "p"),
    [
        pytest.param(ROOM, (box(4, 4, 6, 6),), (5, 5), id="inside-box"),
        pytest.param(ROOM, (L_BLOCK,), (5.5, 7.5), id="inside-L-arm"),
        pytest.param(ROOM, (DIAMOND,), (12, 10), id="inside-rotated-box"),
        pytest.param(ROOM, (box(4, 4, 6, 6), box(6, 4, 8, 6)), (6, 5), id="on-seam-inside-touching-boxes"),
        pytest.param(ROOM, (), (-1, 5), id="outside-boundary"),
        pytest.param(U_HALL, (), (6, 6), id="in-the-notch-of-U"),
    ],
)
def test_outside_free_space_sees_nothing(boundary: np.ndarray, obstacles: tuple[np.ndarray, ...], p: tuple[float, float]) -> None:
    world = World(boundary, obstacles)
    assert not world.contains(np.array([p]))[0]
    got = visibility_polygon(world, p, 3.0)
    assert got.shape == (0, 2)
    assert visibility_reference(boundary, obstacles, p, 3.0).area == 0.0
    # Not for lack of free space in range.
    assert free_space(boundary, obstacles).intersection(shapely.Point(p).buffer(3.0)).area > 1.0


@pytest.mark.parametrize(
    ("p", "r"),
    [
        pytest.param((9, 9), 3.0, id="middle"),
        pytest.param((3.0000001, 10), 3.0, id="just-short-of-the-wall"),
        pytest.param((15.5, 15.5), 1.0, id="between-obstacles"),
    ],
)
def test_no_edge_in_range_is_the_full_disk(p: tuple[float, float], r: float) -> None:
    obstacles = (box(4, 4, 6, 6), box(12, 12, 14.5, 14.5))
    world = World(ROOM, obstacles)
    vertices = visibility_polygon(world, p, r)
    assert np.allclose(np.hypot(*(vertices - p).T), r, rtol=1e-12)
    assert len(vertices) >= 360  # chords at most ARC_STEP = 1 degree apart
    assert Polygon(vertices).is_valid
    want = visibility_reference(ROOM, obstacles, p, r)
    assert want.area == pytest.approx(math.pi * r * r, rel=1e-5)
    assert rel_error(shape(vertices), want) < REL_TOL


@pytest.mark.parametrize(
    ("obstacle", "p", "r", "inward"),
    [
        pytest.param(box(4, 4, 6, 6), (5, 6), 3.0, (0, -1), id="box-top-midpoint"),
        pytest.param(box(4, 4, 6, 6), (4.25, 4), 3.0, (0, 1), id="box-bottom-near-corner"),
        pytest.param(box(4, 4, 6, 6), (6, 5.5), 3.0, (-1, 0), id="box-right-side"),
        pytest.param(DIAMOND, (12, 8), 3.0, (-1, 1), id="rotated-box-edge"),
        pytest.param(np.array([[4, 14], [8, 14], [6, 17]], dtype=float), (6, 14), 4.0, (0, 1), id="triangle-base"),
        pytest.param(np.array([[4, 14], [8, 14], [6, 17]], dtype=float), (7, 15.5), 4.0, (-3, -2), id="triangle-slanted-side"),
    ],
)
def test_robot_on_edge_sees_nothing_on_the_obstacle_side(
    obstacle: np.ndarray, p: tuple[float, float], r: float, inward: tuple[float, float]
) -> None:
    world = World(ROOM, (obstacle,))
    got = shape(visibility_polygon(world, p, r))
    n = np.asarray(inward, dtype=float) / np.hypot(*inward)
    t = np.array([-n[1], n[0]])
    far = 10 * r
    q = np.asarray(p, dtype=float)
    obstacle_side = Polygon([q - far * t, q + far * t, q + far * t + far * n, q - far * t + far * n])
    assert got.intersection(obstacle_side).area < 1e-9
    # ...and everything on the free side: nothing else is in range of these robots.
    assert got.area == pytest.approx(math.pi * r * r / 2, rel=REL_TOL)


def _random_free_points(name: str, count: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` positions in free space (walls included, no clearance) and a range for each."""
    sc = load_scenario(name)
    free = free_space(sc.boundary, sc.obstacles)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    lo, hi = sc.boundary.min(axis=0), sc.boundary.max(axis=0)
    pts = rng.uniform(lo, hi, size=(20 * count, 2))
    pts = pts[shapely.intersects_xy(free, pts[:, 0], pts[:, 1])][:count]
    assert len(pts) == count
    return pts, rng.choice(sc.ranges, size=count)


@pytest.mark.parametrize("name", builtin_names())
def test_random_positions_in_builtin_scenarios(name: str) -> None:
    sc = load_scenario(name)
    world = sc.world()
    pts, ranges = _random_free_points(name, 25)
    for i, (p, r) in enumerate(zip(pts, ranges)):
        vertices = visibility_polygon(world, p, r)
        poly = Polygon(vertices)
        assert poly.is_valid, f"position {i} {p.tolist()} r={r}: {shapely.is_valid_reason(poly)}"
        want = visibility_reference(sc.boundary, sc.obstacles, p, r)
        assert rel_error(poly, want) < REL_TOL, f"position {i} {p.tolist()} r={r}"


@pytest.mark.parametrize("name", ["obstacles3", "obstacles5"])
def test_vertices_and_edge_midpoints_of_builtin_scenarios(name: str) -> None:
    """Every vertex and edge midpoint of the map as a robot position: the corner and edge cases, in bulk."""
    sc = load_scenario(name)
    world = sc.world()
    rings = [sc.boundary, *sc.obstacles]
    points = np.concatenate([np.concatenate([ring, 0.5 * (ring + np.roll(ring, -1, axis=0))]) for ring in rings])
    r = float(sc.ranges.max())
    for p in points:
        want = visibility_reference(sc.boundary, sc.obstacles, p, r)
        vertices = visibility_polygon(world, p, r)
        assert Polygon(vertices).is_valid, f"{p.tolist()}"
        assert rel_error(Polygon(vertices), want) < REL_TOL, f"{p.tolist()}"
