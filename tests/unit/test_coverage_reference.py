"""``swarm coverage`` against an exact reference J, and the reference against a raster.

J_ref = area(union of reference visibility sets) / area(free space), both built
by ``reference`` from the raw scenario polygons without ``swarm.domain.geometry``. The
reference is itself checked against a grid of points with exact segment tests,
so it is not trusted blindly.
"""

from __future__ import annotations

import json
import textwrap
import zlib
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon

from reference import covered_fraction_raster, free_space, visibility_reference
from swarm.app import cli
from swarm.domain.scenario import Scenario, load_scenario

J_TOL = 1e-4
RASTER_TOL = 5e-3

HANDMADE = textwrap.dedent(
    """\
    # A pentagonal hall with a triangle, a square turned 45 degrees and a slanted wall.
    name = "handmade"
    seed = 3

    [environment]
    boundary = [[0, 0], [16, 0], [16, 10], [10, 14], [0, 14]]
    obstacles = [
      [[3, 3], [7, 4], [4, 7]],
      [[11, 4], [13, 6], [11, 8], [9, 6]],
      [[4, 10], [9, 11.5], [8.8, 12.1], [3.8, 10.6]],
    ]

    [[robots]]
    start = [1.0, 1.0]
    range = 4.0
    [[robots]]
    start = [2.0, 1.0]
    range = 5.0
    [[robots]]
    start = [1.0, 2.0]
    range = 6.5
    """
)

SCENARIOS = ["obstacles3", "obstacles4", "obstacles5", "heterogeneous", "handmade"]


@pytest.fixture(scope="module")
def handmade_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scenarios") / "handmade.toml"
    path.write_text(HANDMADE)
    return path


@pytest.fixture(params=SCENARIOS)
def scenario_ref(request: pytest.FixtureRequest, handmade_path: Path) -> str:
    """What ``swarm coverage`` is given: a built-in name or a TOML path."""
    return str(handmade_path) if request.param == "handmade" else str(request.param)


def reference_J(sc: Scenario, positions: np.ndarray, ranges: np.ndarray | None = None) -> float:
    """positions: (M, 2) metres; ranges: (M,) metres (default: the scenario's)."""
    ranges = sc.ranges if ranges is None else ranges
    seen = [visibility_reference(sc.boundary, sc.obstacles, p, r) for p, r in zip(positions, ranges)]
    return float(shapely.union_all(seen).area / free_space(sc.boundary, sc.obstacles).area)


def feasible_configurations(sc: Scenario, count: int) -> list[np.ndarray]:
    """``count`` random (M, 2) configurations: every robot in free space, ``radius`` from
    walls and obstacles and ``2 * radius`` from the others (what a scenario's starts must meet)."""
    free = free_space(sc.boundary, sc.obstacles)
    rng = np.random.default_rng(zlib.crc32(sc.name.encode()))
    lo, hi = sc.boundary.min(axis=0), sc.boundary.max(axis=0)
    configs: list[np.ndarray] = []
    while len(configs) < count:
        x: list[np.ndarray] = []
        while len(x) < len(sc.robots):
            q = rng.uniform(lo, hi)
            if (
                free.covers(Point(q))
                and free.boundary.distance(Point(q)) >= sc.radius
                and all(np.hypot(*(q - o)) >= 2 * sc.radius for o in x)
            ):
                x.append(q)
        configs.append(np.array(x))
    return configs


def positions_arg(x: np.ndarray) -> str:
    """``"x,y;x,y;..."`` with every float written exactly (repr round-trips)."""
    return ";".join(f"{float(a)!r},{float(b)!r}" for a, b in x)


def test_handmade_scenario_is_what_it_claims(handmade_path: Path) -> None:
    sc = load_scenario(handmade_path)
    assert len(sc.obstacles) == 3
    assert not any(shapely.equals(Polygon(o), Polygon(o).envelope) for o in sc.obstacles)  # none is an axis-aligned box


def test_coverage_matches_reference_J(scenario_ref: str) -> None:
    sc = load_scenario(scenario_ref)
    free_area = free_space(sc.boundary, sc.obstacles).area
    for k, x in enumerate(feasible_configurations(sc, 4)):
        got = cli.coverage_main(scenario_ref, positions=positions_arg(x))
        assert got["free_area"] == pytest.approx(free_area, rel=1e-12)
        assert got["J"] == pytest.approx(reference_J(sc, x), abs=J_TOL), f"configuration {k}: {x.tolist()}"


def test_coverage_of_the_starts_matches_reference_J(scenario_ref: str) -> None:
    sc = load_scenario(scenario_ref)
    assert cli.coverage_main(scenario_ref)["J"] == pytest.approx(reference_J(sc, sc.starts), abs=J_TOL)


@pytest.mark.parametrize("name", ["obstacles5", "heterogeneous"])
def test_cli_prints_reference_J(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    sc = load_scenario(name)
    x = feasible_configurations(sc, 1)[0]
    assert cli.main(["coverage", name, "--positions", positions_arg(x)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"J", "free_area"}
    assert out["J"] == pytest.approx(reference_J(sc, x), abs=J_TOL)
    assert out["free_area"] == pytest.approx(free_space(sc.boundary, sc.obstacles).area, rel=1e-12)


def test_reference_agrees_with_raster(scenario_ref: str) -> None:
    sc = load_scenario(scenario_ref)
    for k, x in enumerate(feasible_configurations(sc, 2)):
        raster = covered_fraction_raster(sc.boundary, sc.obstacles, x, sc.ranges, n=250)
        assert raster == pytest.approx(reference_J(sc, x), abs=RASTER_TOL), f"configuration {k}: {x.tolist()}"


def test_raster_sees_shadows() -> None:
    """The raster is a check only if it tells a shadow from a disk: one robot beside one box."""
    boundary = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], dtype=float)
    obstacle = np.array([[4, 4], [6, 4], [6, 6], [4, 6]], dtype=float)
    x, r = np.array([[2.0, 5.0]]), np.array([6.0])
    free_area = Polygon(boundary).area - Polygon(obstacle).area
    disk_only = Point(2, 5).buffer(6.0, quad_segs=256).intersection(free_space(boundary, [obstacle])).area / free_area
    raster = covered_fraction_raster(boundary, [obstacle], x, r, n=250)
    assert raster < disk_only - 0.05
    assert raster == pytest.approx(visibility_reference(boundary, [obstacle], x[0], 6.0).area / free_area, abs=RASTER_TOL)


def test_position_outside_free_space_contributes_nothing(scenario_ref: str) -> None:
    sc = load_scenario(scenario_ref)
    x = feasible_configurations(sc, 1)[0]
    inside = np.array(Polygon(sc.obstacles[0]).representative_point().coords[0])
    outside = sc.boundary.min(axis=0) - 1.0
    y = x.copy()
    y[0], y[1] = inside, outside
    rest = reference_J(sc, x[2:], sc.ranges[2:])
    from swarm.app.sim import true_coverage
    from swarm.domain.errors import ScenarioError

    got = true_coverage(sc.world(), y, sc.ranges)
    assert got == pytest.approx(rest, abs=J_TOL)
    # The command line refuses such a configuration instead of printing a J for it.
    with pytest.raises(ScenarioError, match="position 1 .* is not in free space"):
        cli.coverage_main(scenario_ref, positions=positions_arg(y))
    # The two robots did matter where they were.
    assert reference_J(sc, x) > rest + 1e-3
