"""Generated environments (swarm.app.generate): valid, reproducible, passable, with valid starts."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point

from bench.environments import TEST_SEEDS, TUNE_SEEDS, environments
from swarm.app.cli import main
from swarm.app.generate import (
    FAMILIES,
    PASS_MARGIN,
    START_CLEARANCE,
    check_environment,
    families,
    generate,
    generate_toml,
)
from swarm.domain.scenario import load_scenario, parse_scenario

CASES = [(f, s) for f in FAMILIES for s in (0, 1, 2, 7, 101)]


@pytest.mark.parametrize(("family", "seed"), CASES)
def test_generated_scenario_round_trips_through_the_toml_parser(family: str, seed: int, tmp_path) -> None:
    text = generate_toml(family, seed)
    sc = parse_scenario(text)  # raises ScenarioError on any problem
    path = tmp_path / "env.toml"
    path.write_text(text)
    again = load_scenario(path)
    assert again.name == sc.name == f"{family}{seed}"
    assert np.array_equal(again.boundary, sc.boundary)
    assert len(again.obstacles) == len(sc.obstacles) and all(np.array_equal(a, b) for a, b in zip(again.obstacles, sc.obstacles))
    assert np.array_equal(again.starts, sc.starts) and np.array_equal(again.ranges, sc.ranges)
    assert generate(family, seed).text == text


@pytest.mark.parametrize(("family", "seed"), CASES)
def test_free_space_is_connected_and_passable(family: str, seed: int) -> None:
    sc = generate(family, seed)
    world = sc.world()
    holes = shapely.union_all([shapely.Polygon(o) for o in sc.obstacles])
    free = shapely.Polygon(sc.boundary).difference(holes)
    assert free.geom_type == "Polygon"
    assert free.buffer(-(sc.radius + PASS_MARGIN)).geom_type == "Polygon"
    assert world.area == pytest.approx(free.area)
    assert check_environment(sc.boundary, sc.obstacles) == []


@pytest.mark.parametrize(("family", "seed"), CASES)
def test_team_starts_together_clear_of_walls_and_in_sight_of_each_other(family: str, seed: int) -> None:
    sc = generate(family, seed)
    world = sc.world()
    x, r = sc.starts, sc.ranges
    assert 4 <= len(x) <= 8
    assert np.all(world.contains(x))
    assert all(world.clearance(p) >= sc.radius + START_CLEARANCE - 1e-9 for p in x)
    for i in range(len(x)):
        for j in range(i + 1, len(x)):
            assert math.dist(x[i], x[j]) >= 0.5
            assert math.dist(x[i], x[j]) < r.min()
            assert world.free.covers(LineString([x[i], x[j]]))
    ratio = float(np.sum(np.pi * r**2)) / world.area
    assert 0.3 < ratio < 2.0  # drawn for 0.6-1.5, then ranges clipped to 2-8 m
    assert all(world.free.covers(Point(p).buffer(sc.radius)) for p in x)


@pytest.mark.parametrize("family", FAMILIES)
def test_same_seed_same_text_different_seeds_differ(family: str) -> None:
    texts = [generate_toml(family, s) for s in range(4)]
    assert texts == [generate_toml(family, s) for s in range(4)]
    assert len(set(texts)) == 4


def test_unknown_family_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown environment family"):
        generate_toml("castle", 0)


def test_families_and_seed_splits() -> None:
    assert families() == FAMILIES == ("office", "hall", "building")
    assert list(TUNE_SEEDS) == list(range(10)) and list(TEST_SEEDS) == list(range(100, 108))
    assert not set(TUNE_SEEDS) & set(TEST_SEEDS)
    assert len(environments("test")) == 24 and len(environments("tune")) == 30


def test_cli_writes_the_generated_toml(tmp_path, capsys) -> None:
    out = tmp_path / "office.toml"
    assert main(["scenarios", "--generate", "office", "--seed", "4", "-o", str(out)]) == 0
    assert out.read_text() == generate_toml("office", 4)
    assert main(["scenarios", "--generate", "hall", "--seed", "2"]) == 0
    assert capsys.readouterr().out == generate_toml("hall", 2)
