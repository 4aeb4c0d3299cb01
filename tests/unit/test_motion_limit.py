"""One motion limit for every controller: at most [robot] max_step per step, straight, inside the safe region."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.app.sim import simulate
from swarm.domain import ScenarioError
from swarm.domain.feasibility import Feasibility
from swarm.domain.scenario import DEFAULT_MAX_STEP, load_scenario, parse_scenario

SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])


def _open(m: int, *, max_step: float = 0.25, separation: float = 0.3) -> Feasibility:
    return Feasibility([SQUARE] * m, 0.15, separation=separation, max_step=max_step)


def test_a_long_move_is_cut_to_max_step_along_the_same_line() -> None:
    x = np.array([[2.0, 2.0], [6.0, 6.0]])
    wanted = np.array([[5.0, 6.0], [6.1, 6.0]])
    y = _open(2).limit(x, wanted)
    np.testing.assert_allclose(y[0], [2.0 + 0.25 * 0.6, 2.0 + 0.25 * 0.8])  # 3-4-5 direction, 0.25 m
    np.testing.assert_array_equal(y[1], wanted[1])  # within the limit: untouched


def test_moves_within_the_limit_are_returned_bit_for_bit() -> None:
    x = np.array([[2.0, 2.0], [6.0, 6.0]])
    wanted = x + np.array([[0.1, -0.2], [0.0, 0.25]])
    y = _open(2).limit(x, wanted)
    assert y.tobytes() == wanted.tobytes()


def test_a_cut_move_that_leaves_the_safe_region_holds() -> None:
    # Robot 0 sees only a thin strip: the shortened move towards (1, 5) leaves it.
    strip = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.5], [0.0, 0.5]])
    feas = Feasibility([strip, SQUARE], 0.15, max_step=0.25)
    x = np.array([[1.0, 0.25], [6.0, 6.0]])
    y = feas.limit(x, np.array([[1.0, 5.0], [9.0, 6.0]]))
    np.testing.assert_array_equal(y[0], x[0])
    np.testing.assert_allclose(y[1], [6.25, 6.0])


def test_cut_moves_that_collide_hold_until_the_separation_holds() -> None:
    # Two robots 0.5 m apart swap places: cut to 0.25 m each they would meet.
    x = np.array([[4.0, 5.0], [4.5, 5.0]])
    y = _open(2, separation=0.3).limit(x, np.array([[4.5, 5.0], [4.0, 5.0]]) + [[3.0, 0.0], [-3.0, 0.0]])
    d = np.hypot(*(y[0] - y[1]))
    assert d >= 0.3
    assert np.all(np.hypot(*(y - x).T) <= 0.25 + 1e-12)


def test_max_step_is_a_scenario_field_with_a_default() -> None:
    assert load_scenario("convex").max_step == DEFAULT_MAX_STEP == 0.25
    text = load_scenario("convex").text + "\n[robot]\nmax_step = 0.4\n"
    sc = parse_scenario(text, source="t.toml")
    assert sc.max_step == 0.4 and sc.mission().max_step == 0.4


@pytest.mark.parametrize(("value", "message"), [("0", "must be positive, got 0.0"), ("-1", "must be positive"), ('"far"', "expected a number")])
def test_a_bad_max_step_is_refused_naming_the_field(value: str, message: str) -> None:
    text = load_scenario("convex").text + f"\n[robot]\nmax_step = {value}\n"
    with pytest.raises(ScenarioError, match="robot.max_step") as err:
        parse_scenario(text, source="t.toml")
    assert message in str(err.value)


@pytest.mark.parametrize("algorithm", ["cao", "spsa", "hybrid", "baseline"])
def test_no_controller_moves_a_robot_further_than_max_step(algorithm: str) -> None:
    sc = load_scenario("obstacles5").replace(algorithm=algorithm, iterations=40, seed=2)
    pos = np.array(simulate(sc).positions)  # (steps, M, 2), true positions, noiseless
    steps = np.hypot(*(np.diff(pos, axis=0)).transpose(2, 0, 1))
    assert steps.max() <= sc.max_step + 1e-9
    assert steps.max() > 0.2  # and the limit is reached, so the check is not vacuous
