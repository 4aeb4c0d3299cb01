"""The compiled feasibility test against shapely: inside the polygon and farther than the radius from its boundary.

The reference is exact set algebra in shapely (``contains`` and the distance to the
ring), not a buffered polygon: ``buffer(-r)`` draws the arcs at reflex corners with
chords, so it admits points a little closer than r there.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from swarm.domain.feasibility import Feasibility
from swarm.domain.geometry import visibility_polygon
from swarm.domain.scenario import builtin_names, load_scenario

RADIUS = 0.15


def _reference(ring: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    poly = Polygon(ring)
    inside = shapely.contains_xy(poly, points[:, 0], points[:, 1])
    dist = shapely.distance(poly.exterior, shapely.points(points))
    return np.asarray(inside & (dist > radius), dtype=bool)


def _band(ring: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """Points within rounding of the decision's boundary, where either answer is right."""
    dist = shapely.distance(Polygon(ring).exterior, shapely.points(points))
    return np.abs(dist - radius) < 1e-9


@pytest.mark.parametrize("name", builtin_names())
def test_safe_points_match_exact_set_algebra_on_every_builtin(name: str) -> None:
    sc = load_scenario(name)
    world = sc.world()
    rng = np.random.default_rng(7)
    for p, r in zip(sc.starts, sc.ranges):
        ring = visibility_polygon(world, p, r)
        pts = p + rng.uniform(-r - 0.5, r + 0.5, size=(3000, 2))
        # Points close to the ring too, where the radius decides.
        verts = ring[rng.integers(0, len(ring), 1000)]
        pts = np.concatenate([pts, verts + rng.normal(0.0, 2 * RADIUS, size=verts.shape)])
        got = Feasibility([ring], RADIUS).robot_ok(0, pts)
        want = _reference(ring, pts, RADIUS)
        undecided = _band(ring, pts, RADIUS)
        assert np.array_equal(got[~undecided], want[~undecided])
        assert got.any() and (~got).any()


def test_a_reflex_corner_keeps_the_full_radius_where_a_buffer_would_not() -> None:
    # An L-shaped room with its reflex corner at (1, 1). buffer(-r, quad_segs=4) rounds
    # the corner with chords 22.5 degrees long, which pass 0.981 r from it: a point at
    # 0.99 r, beside a chord's middle, is admitted by the buffer and refused here.
    ring = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    a = np.radians(180.0 + 22.5 + 11.25)
    u = np.array([np.cos(a), np.sin(a)])
    near, far = np.array([1.0, 1.0]) + 0.99 * RADIUS * u, np.array([1.0, 1.0]) + 1.01 * RADIUS * u
    buffered = Polygon(ring).buffer(-RADIUS, quad_segs=4)
    assert shapely.contains_xy(buffered, *near) and shapely.contains_xy(buffered, *far)
    assert Feasibility([ring], RADIUS).robot_ok(0, np.array([near, far])).tolist() == [False, True]


def test_candidates_check_every_robot_and_the_separation() -> None:
    square = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], dtype=float)
    f = Feasibility([square, square + [10.0, 0.0]], RADIUS, separation=0.5)
    c = np.array(
        [
            [[1.0, 1.0], [11.0, 1.0]],  # both safe
            [[1.0, 1.0], [1.0, 1.0]],  # robot 1 outside its own polygon
            [[0.1, 1.0], [11.0, 1.0]],  # robot 0 within the radius of its wall
        ]
    )
    assert f(c).tolist() == [True, False, False]
    close = Feasibility([square, square], RADIUS, separation=0.5)
    assert close(np.array([[[1.0, 1.0], [1.4, 1.0]], [[1.0, 1.0], [1.6, 1.0]]])).tolist() == [False, True]


def test_every_candidate_of_a_random_team_matches_robot_by_robot() -> None:
    sc = load_scenario("obstacles5")
    world = sc.world()
    polys = [visibility_polygon(world, p, r) for p, r in zip(sc.starts, sc.ranges)]
    f = Feasibility(polys, sc.radius, separation=0.4)
    rng = np.random.default_rng(3)
    c = sc.starts[None] + 0.6 * rng.standard_normal((400, len(polys), 2))
    each = np.all([f.robot_ok(i, c[:, i]) for i in range(len(polys))], axis=0)
    d = np.linalg.norm(c[:, :, None] - c[:, None, :], axis=-1)
    apart = np.all(d[:, *np.triu_indices(len(polys), 1)] >= 0.4, axis=1)
    assert np.array_equal(f(c), each & apart)
    assert f(c).any() and (~f(c)).any()


def test_an_empty_polygon_admits_nothing_and_a_wrong_team_size_is_refused() -> None:
    f = Feasibility([np.empty((0, 2)), np.array([[0, 0], [1, 0], [0, 1]], dtype=float)], RADIUS)
    assert not f.robot_ok(0, np.array([[0.2, 0.2]]))[0]
    with pytest.raises(ValueError, match="3 robots, the polygons for 2"):
        f(np.zeros((1, 3, 2)))
    assert f(np.zeros((0, 2, 2))).shape == (0,)
