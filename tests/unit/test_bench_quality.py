"""What ``python -m bench quality`` computes: the oracle, the baseline, the statistics, the report."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import bench.__main__
from bench import quality
from bench.oracle import OracleResult, admissible, oracle, upper_bound
from bench.quality import checkpoints, make_scenario, markdown, run, run_loop, spread, steps_to_fraction
from coordinator.baseline import Baseline
from swarm.domain.feasibility import Feasibility
from swarm.domain.optimizer import make_optimizer
from swarm.domain.geometry import union_area, visibility_polygon
from swarm.domain.rng import stream
from swarm.domain.scenario import Scenario, load_scenario
from swarm.app.sim import simulate

# --- the oracle -------------------------------------------------------------------------


@functools.cache
def _oracle(name: str) -> tuple[Scenario, OracleResult]:
    sc = load_scenario(name)
    return sc, oracle(sc.world(), sc.ranges, sc.radius, seed=3, restarts=2, points=120)


def _exact_J(sc: Scenario, positions: np.ndarray) -> float:
    world = sc.world()
    return union_area([visibility_polygon(world, p, r) for p, r in zip(positions, sc.ranges)]) / world.area


@pytest.mark.parametrize("name", ["obstacles3", "heterogeneous"])
def test_oracle_reports_the_exact_J_of_the_configuration_it_returns(name: str) -> None:
    sc, res = _oracle(name)
    exact = _exact_J(sc, res.positions)
    assert res.J <= exact
    assert res.J == pytest.approx(exact, rel=0, abs=1e-12)


@pytest.mark.parametrize("name", ["obstacles3", "heterogeneous"])
def test_oracle_configuration_is_feasible(name: str) -> None:
    sc, res = _oracle(name)
    world = sc.world()
    x = res.positions
    assert x.shape == (len(sc.robots), 2)
    assert world.contains(x).all()
    assert min(world.clearance(p) for p in x) >= sc.radius
    assert min(math.dist(x[i], x[j]) for i in range(len(x)) for j in range(i + 1, len(x))) >= 2 * sc.radius


@pytest.mark.parametrize("name", ["obstacles3", "heterogeneous"])
def test_oracle_beats_the_start_and_stays_under_the_bound(name: str) -> None:
    sc, res = _oracle(name)
    assert res.J >= _exact_J(sc, sc.starts)
    assert res.J <= res.upper_bound


def test_admissible_rejects_each_kind_of_violation() -> None:
    sc = load_scenario("obstacles3")
    world = sc.world()
    good = np.array([[2.0, 2.0], [10.0, 10.0], [18.0, 18.0]])
    assert admissible(world, good, sc.radius)
    assert not admissible(world, good + [[0.0, 0.0], [0.0, 0.0], [1.9, 0.0]], sc.radius)  # 0.1 m from the east wall
    assert not admissible(world, np.array([[2.0, 2.0], [6.0, 5.0], [18.0, 18.0]]), sc.radius)  # inside an obstacle
    assert not admissible(world, np.array([[2.0, 2.0], [2.25, 2.0], [18.0, 18.0]]), sc.radius)  # 0.25 m < 2 radii apart


def test_upper_bound_is_the_disks_over_the_free_area_capped_at_one() -> None:
    assert upper_bound(np.array([1.0, 2.0]), 100.0) == pytest.approx(5.0 * math.pi / 100.0)
    assert upper_bound(np.array([3.5, 3.5, 3.5, 3.5]), 100.0) == 1.0
    # obstacles3: 20 x 20 minus obstacles of 8, 12, 8 and 8 m^2; three robots with r = 5 m.
    _, res = _oracle("obstacles3")
    assert res.upper_bound == pytest.approx(3 * math.pi * 25.0 / 364.0)


# --- statistics -------------------------------------------------------------------------


def test_steps_to_95_percent_counts_steps_from_one_to_the_first_crossing() -> None:
    assert steps_to_fraction([0.1, 0.5, 0.9, 0.95, 0.7, 1.0]) == 4
    assert steps_to_fraction([0.2, 0.96, 0.5, 0.8, 1.0]) == 2  # a later dip does not move it
    assert steps_to_fraction([0.1, 0.8, 0.6]) == 2  # 95% of the final J, not of the best
    assert steps_to_fraction([0.5, 0.5, 0.5]) == 1
    assert steps_to_fraction([0.1, 0.2, 0.4, 0.5], fraction=0.5) == 3


def test_spread_is_median_and_min_max() -> None:
    assert spread([3.0, 1.0, 2.0]) == {"median": 2.0, "min": 1.0, "max": 3.0}
    assert spread([4.0, 1.0, 2.0, 3.0]) == {"median": 2.5, "min": 1.0, "max": 4.0}
    assert spread([0.7]) == {"median": 0.7, "min": 0.7, "max": 0.7}


def test_checkpoints() -> None:
    assert checkpoints(500) == [100, 200, 300, 500]
    assert checkpoints(150) == [30, 60, 90, 150]


def test_environments_are_the_builtins_and_the_held_out_generated_set() -> None:
    envs = quality.default_environments()
    assert envs[:5] == ["convex", "heterogeneous", "obstacles3", "obstacles4", "obstacles5"]
    assert len(envs) == 5 + 24 and {quality.family_of(e) for e in envs} == {"built-in", "office", "hall", "building"}
    assert all(int(e.removeprefix(quality.family_of(e))) >= 100 for e in envs[5:])  # the test seeds, never the tuning ones
    assert quality.environment("hall103").name == "hall103"
    with pytest.raises(ValueError, match="unknown environment 'maze3'"):
        quality.family_of("maze3")


# --- the loop and the baseline ----------------------------------------------------------


def test_bench_loop_is_swarm_sim_with_the_optimizer_named() -> None:
    sc = make_scenario("obstacles5", noise="noisy", seed=2, iterations=20)
    ref, mine = simulate(sc.replace(algorithm="cao")), run_loop(sc, "cao")
    assert mine.J == ref.J
    assert mine.J_true == ref.J_true
    assert mine.positions == ref.positions
    assert mine.distance == ref.distance


def test_baseline_is_registered() -> None:
    assert isinstance(make_optimizer(load_scenario("convex").mission(), "baseline"), Baseline)


def test_baseline_is_deterministic() -> None:
    def go(seed: int) -> tuple[list[float], list[list[list[float]]]]:
        res = run_loop(make_scenario("obstacles5", noise="noisy", seed=seed, iterations=30), "baseline")
        return res.J, res.positions

    a, b, other = go(4), go(4), go(5)
    assert a == b
    assert other[0] != a[0]


class _Only:
    """A feasibility stub admitting only the configurations listed (every one if none is)."""

    def __init__(self, *allowed: np.ndarray, everything: bool = False) -> None:
        self.allowed = allowed
        self.everything = everything

    def __call__(self, candidates: np.ndarray) -> np.ndarray:
        return np.array([self.everything or any(np.array_equal(c, a) for a in self.allowed) for c in candidates])


def test_baseline_keeps_only_improvements_and_perturbs_its_best() -> None:
    mission = load_scenario("convex").mission()
    opt = Baseline(mission)
    anywhere = _Only(everything=True)
    x0 = np.array([r.start for r in mission.robots])
    Js = [0.3, 0.5, 0.4, 0.6, 0.6, 0.2, 0.59]
    best_J, best_x = -1.0, x0
    x = x0
    for k, J in enumerate(Js):
        opt.observe(k, x, J)
        if J > best_J:
            best_J, best_x = J, x
        assert opt.best_J == best_J  # never a worse (or equal) J
        np.testing.assert_array_equal(opt.best_x, best_x)
        proposal = opt.propose(k, x, anywhere)  # type: ignore[arg-type]
        zeta = np.stack([stream(mission.seed, "baseline", robot=r.id, step=k).standard_normal(2) for r in mission.robots])
        np.testing.assert_array_equal(proposal, best_x + opt.alpha(k) * zeta)  # around the best, not where it is
        x = proposal


def test_baseline_takes_the_first_feasible_trial() -> None:
    sc = load_scenario("obstacles5").replace(c=1.0)  # 1 m trials from the start: many hit the wall or a robot
    mission = sc.mission()
    opt = Baseline(mission)
    x = sc.starts
    opt.observe(1, x, 0.1)
    trials = opt.trials(1, x)
    assert trials.shape == (mission.optimizer.N, len(mission.robots), 2)
    np.testing.assert_array_equal(opt.propose(1, x, _Only(trials[5], trials[2])), trials[2])  # type: ignore[arg-type]
    # With the real rule, built from the polygons sensed at the start.
    world = sc.world()
    feasible = Feasibility.for_mission([visibility_polygon(world, p, r) for p, r in zip(x, sc.ranges)], mission)
    ok = feasible(trials)
    assert not ok[0] and ok.any()
    np.testing.assert_array_equal(opt.propose(1, x, feasible), trials[np.flatnonzero(ok)[0]])


def test_baseline_goes_back_to_its_best_or_holds_when_no_trial_is_feasible() -> None:
    mission = load_scenario("convex").mission()
    opt = Baseline(mission)
    best = np.array([r.start for r in mission.robots])
    worse = best + 0.1
    opt.observe(0, best, 0.5)
    opt.observe(1, worse, 0.4)
    np.testing.assert_array_equal(opt.propose(1, worse, _Only(best)), best)  # type: ignore[arg-type]
    np.testing.assert_array_equal(opt.propose(1, worse, _Only()), worse)  # type: ignore[arg-type]
    np.testing.assert_array_equal(opt.propose(2, best, _Only()), best)  # type: ignore[arg-type]


def test_baseline_alpha_is_caos_schedule() -> None:
    mission = load_scenario("convex").replace(c=0.3, eta=0.2).mission()
    opt, cao = Baseline(mission), make_optimizer(mission, "cao")
    for k in (0, 1, 10, 499):
        assert opt.alpha(k) == pytest.approx(0.3 / (k + 1) ** 0.2)
        assert opt.alpha(k) == cao.alpha(k)  # type: ignore[attr-defined]


# --- the report -------------------------------------------------------------------------


def _results() -> dict[str, Any]:
    def s(median: float, lo: float, hi: float) -> dict[str, float]:
        return {"median": median, "min": lo, "max": hi}

    def row(env: str, method: str, base: float) -> dict[str, Any]:
        return {
            "scenario": env,
            "family": quality.family_of(env),
            "noise": "noiseless",
            "method": method,
            "summary": {
                "J_true@2": s(base, base - 0.1, base + 0.1),
                "J_true@10": s(base + 0.2, base + 0.1, base + 0.3),
                "J/oracle@2": s(base / 2, base / 2 - 0.01, base / 2 + 0.01),
                "J/oracle@10": s(base, base - 0.02, base + 0.02),
                "steps_to_95%": s(7.0, 5.0, 9.0),
                "distance_m": s(12.5, 10.25, 14.75),
            },
        }

    results = {
        "command": "python -m bench quality --test",
        "machine": {"cpus": 64, "python": "3.11.0", "platform": "TestOS-1.0", "processor": "z80"},
        "settings": {
            "scenarios": ["convex", "office100"],
            "seeds": [1, 2],
            "iterations": 10,
            "checkpoints": [2, 10],
            "noise": {"noiseless": {"pose_noise": 0.0, "range_noise": 0.0}},
            "methods": ["cao", "baseline"],
            "oracle": {"restarts": 3, "points": 50},
        },
        "oracle": {
            "convex": {"robots": 4, "start_J": 0.2468, "J": 0.9876, "source": "restart 0", "upper_bound": 1.0, "evaluations": 4321, "wall_s": 2.5},
            "office100": {"robots": 6, "start_J": 0.1, "J": 0.8, "source": "seed 0", "upper_bound": 1.0, "evaluations": 99, "wall_s": 9.0},
        },
        "rows": [row("convex", "cao", 0.61), row("convex", "baseline", 0.43), row("office100", "cao", 0.81), row("office100", "baseline", 0.23)],
        "wall_s": 98.7,
        "cpu_s": 180.4,
        "workers": 2,
    }
    return json.loads(json.dumps(results))


def test_markdown_is_generated_from_the_results() -> None:
    md = markdown(_results())
    first, *rest = md.splitlines()
    assert "`python -m bench quality --test`" in first
    assert "64 CPUs" in first and "TestOS-1.0" in first
    assert "in 99 s wall (180 s of CPU" in first and "2 worker processes" in first
    assert "| family | environments | cao | baseline |" in rest
    # per family: median over environments of the median over seeds / the worst single run
    assert "| built-in | 1 | 0.610 / 0.590 | 0.430 / 0.410 |" in rest
    assert "| office | 1 | 0.810 / 0.790 | 0.230 / 0.210 |" in rest
    assert "| overall | 2 | 0.710 / 0.590 | 0.330 / 0.210 |" in rest
    assert "| convex | 4 | 0.247 | 0.9876 | restart 0 | 1.0000 | 0.988 | 2.5 |" in rest
    assert "| environment | method | J_true@2 | J_true@10 | J / oracle@10 | steps to 95% | distance m |" in rest
    assert "| convex | cao | 0.610 (0.510–0.710) | 0.810 (0.710–0.910) | 0.610 (0.590–0.630) | 7 (5–9) | 12.5 (10.2–14.8) |" in rest


def test_run_writes_json_md_and_png_consistent_with_the_runs(tmp_path: Path) -> None:
    results = run(
        scenarios=["convex"],
        seeds=[1, 2],
        iterations=12,
        noises=["noiseless"],
        methods=["cao", "baseline"],
        oracle_settings={"restarts": 1, "points": 40},
        workers=1,
        out=tmp_path,
        command="python -m bench quality (test)",
    )
    saved = json.loads((tmp_path / "quality.json").read_text())
    assert (tmp_path / "quality.md").read_text() == markdown(saved)
    assert (tmp_path / "quality_curves_noiseless.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert saved["settings"]["checkpoints"] == [2, 4, 7, 12]
    J_oracle = saved["oracle"]["convex"]["J"]
    assert J_oracle == results["oracle"]["convex"]["J"]
    row = next(r for r in saved["rows"] if r["method"] == "baseline")
    curves = [run_loop(make_scenario("convex", noise="noiseless", seed=s, iterations=12), "baseline") for s in (1, 2)]
    assert row["per_seed"]["J_true@7"] == [c.J_true[6] for c in curves]
    assert row["per_seed"]["J/oracle@12"] == [c.J_true[-1] / J_oracle for c in curves]
    assert row["per_seed"]["steps_to_95%"] == [steps_to_fraction(c.J_true) for c in curves]
    assert row["per_seed"]["distance_m"] == [sum(c.distance) for c in curves]
    assert row["summary"]["J_true@12"] == spread(c.J_true[-1] for c in curves)
    # The oracle polished the best on-line final configuration: no run beats it.
    assert all(v <= 1.0 for r in saved["rows"] for v in r["per_seed"]["J/oracle@12"])


def test_the_oracle_polishes_the_best_known_configuration_and_keeps_a_better_one(tmp_path: Path) -> None:
    stored = json.loads(quality.KNOWN_BEST.read_text())["convex"]
    known = tmp_path / "known.json"
    known.write_text(json.dumps({"convex": stored}))
    small = dict(scenarios=["convex"], seeds=[1], iterations=6, noises=["noiseless"], methods=["baseline"], oracle_settings={"restarts": 1, "points": 40}, workers=1)
    res = run(**small, out=tmp_path / "a", known_best=known)
    o = res["oracle"]["convex"]
    assert o["J"] >= stored["J"] and o["source"].startswith("seed 1")  # the weak search alone finds less (below)
    assert json.loads(known.read_text())["convex"]["J"] == max(o["J"], stored["J"])
    alone = run(**small, out=tmp_path / "b")["oracle"]["convex"]
    assert alone["J"] < stored["J"]
    fresh = tmp_path / "fresh.json"  # none yet: the file is made from this run's oracle
    run(**small, out=tmp_path / "c", known_best=fresh)
    assert json.loads(fresh.read_text())["convex"]["J"] == alone["J"]
    known.write_text("{not json")
    with pytest.raises(ValueError, match="known.json"):
        run(**small, out=tmp_path / "d", known_best=known)


def test_quick_flag_runs_the_quick_preset(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: dict[str, Any] = {}
    monkeypatch.setattr(quality, "run", lambda **kw: seen.update(kw))
    assert bench.__main__.main(["quality", "--quick", "--workers", "1"]) == 0
    assert seen["seeds"] == quality.QUICK["seeds"] and seen["iterations"] == quality.QUICK["iterations"]
    assert seen["scenarios"] == quality.QUICK["scenarios"] and seen["workers"] == 1
    assert seen["out"] == "bench/results/local/quick"
    assert seen["command"] == "python -m bench quality --quick --workers 1"
    seen.clear()
    assert bench.__main__.main(["quality"]) == 0
    assert seen == {"workers": 2, "out": "bench/results/local", "command": "python -m bench quality", "known_best": quality.KNOWN_BEST}
