"""The offline oracle (bench.oracle): deterministic, admissible, never worse than the seeds it is given."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.oracle import admissible, oracle
from swarm.app.generate import generate
from swarm.app.sim import true_coverage
from swarm.domain.rng import PURPOSES
from swarm.domain.scenario import load_scenario

SMALL = {"restarts": 3, "points": 120, "coarse_step": 0.25, "min_step": 0.1, "polish": 1}


@pytest.fixture(scope="module")
def obstacles3():
    sc = load_scenario("obstacles3")
    return sc, sc.world()


def test_oracle_is_deterministic(obstacles3) -> None:
    sc, world = obstacles3
    a = oracle(world, sc.ranges, sc.radius, seed=5, **SMALL)
    b = oracle(world, sc.ranges, sc.radius, seed=5, **SMALL)
    assert np.array_equal(a.positions, b.positions) and a.J == b.J and a.source == b.source
    assert "oracle" in PURPOSES


def test_oracle_is_admissible_and_reports_its_exact_J(obstacles3) -> None:
    sc, world = obstacles3
    res = oracle(world, sc.ranges, sc.radius, seed=1, **SMALL)
    assert admissible(world, res.positions, sc.radius)
    assert res.J == pytest.approx(true_coverage(world, res.positions, sc.ranges), abs=1e-12)
    assert res.J <= res.upper_bound and res.gap == pytest.approx(res.upper_bound - res.J)
    assert res.J > true_coverage(world, sc.starts, sc.ranges)


def test_oracle_is_never_worse_than_a_seed(obstacles3) -> None:
    sc, world = obstacles3
    strong = oracle(world, sc.ranges, sc.radius, seed=2, **SMALL)
    weak = {"restarts": 1, "points": 30, "coarse_step": 1.0, "min_step": 1.0, "polish": 1}
    inadmissible = sc.starts.copy()
    inadmissible[1] = inadmissible[0]  # two robots on one spot
    res = oracle(world, sc.ranges, sc.radius, seed=2, seeds=[sc.starts, strong.positions, inadmissible], **weak)
    assert res.seed_J[0] == pytest.approx(true_coverage(world, sc.starts, sc.ranges))
    assert res.seed_J[1] == pytest.approx(strong.J)
    assert math.isnan(res.seed_J[2])
    assert res.J >= strong.J
    assert admissible(world, res.positions, sc.radius)


def test_oracle_on_a_generated_office() -> None:
    sc = generate("office", 2)
    world = sc.world()
    res = oracle(world, sc.ranges, sc.radius, seed=sc.seed, **{**SMALL, "restarts": 2, "points": 100})
    assert admissible(world, res.positions, sc.radius)
    assert true_coverage(world, sc.starts, sc.ranges) < res.J <= res.upper_bound
