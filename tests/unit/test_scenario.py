"""Scenario TOML: the documented shape loads field by field; bad files fail clearly.

Bad files are driven through the real console entry point
(``python -m swarm coverage FILE``) so the test sees exactly what a user sees:
exit status 2, the file, the field path and the offending value on stderr, and
never a traceback. The processes are started together and reaped in a module
fixture, so the whole table costs about one interpreter start-up per core.
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from swarm.app import cli
from swarm.domain.errors import ScenarioError
from swarm.domain.scenario import (
    OptimizerSettings,
    RobotSpec,
    SensorSettings,
    builtin_names,
    load_scenario,
    parse_scenario,
)

OFFICE = """\
name = "office"
seed = 7
[environment]
boundary = [[0,0],[24,0],[24,16],[0,16]]
obstacles = [[[3,2],[6,2],[6,3.5],[3,3.5]]]
[[robots]]
start = [1.0, 8.0]
range = 5.0
id = "r1"
[optimizer]
algorithm = "cao"
iterations = 300
L = 21
N = 30
T_h = 10
c = 0.2
eta = 0.15
hybrid_spsa_steps = 15
[sensor]
pose_noise = 0.0
range_noise = 0.0
[robot]
radius = 0.15
"""

# The same shape with every value moved off its default, so a field that is
# silently dropped (and defaulted) cannot pass.
OFFICE_CHANGED = (
    OFFICE.replace('name = "office"', 'name = "office-b"')
    .replace("seed = 7", "seed = 12")
    .replace("[[3,2],[6,2],[6,3.5],[3,3.5]]", "[[3,2],[6,2],[6,3.5],[3,3.5]], [[10,10],[12,10],[11,12]]")
    .replace(
        'start = [1.0, 8.0]\nrange = 5.0\nid = "r1"',
        'start = [1.5, 8.25]\nrange = 4.5\nid = "scout"\n[[robots]]\nstart = [20, 4]\nrange = 6',
    )
    .replace('algorithm = "cao"', 'algorithm = "hybrid"')
    .replace("iterations = 300", "iterations = 123")
    .replace("L = 21", "L = 9")
    .replace("N = 30", "N = 17")
    .replace("T_h = 10", "T_h = 4")
    .replace("c = 0.2", "c = 1")
    .replace("eta = 0.15", "eta = 0.4")
    .replace("hybrid_spsa_steps = 15", "hybrid_spsa_steps = 7")
    .replace("pose_noise = 0.0", "pose_noise = 0.02")
    .replace("range_noise = 0.0", "range_noise = 0.03")
    .replace("radius = 0.15", "radius = 0.2\ncomm_radius = 7.5")
)


def test_documented_shape_loads_every_field(tmp_path: Path) -> None:
    path = tmp_path / "office.toml"
    path.write_text(OFFICE)
    sc = load_scenario(path)
    assert sc.name == "office"
    assert sc.seed == 7
    np.testing.assert_array_equal(sc.boundary, [[0, 0], [24, 0], [24, 16], [0, 16]])
    assert len(sc.obstacles) == 1
    np.testing.assert_array_equal(sc.obstacles[0], [[3, 2], [6, 2], [6, 3.5], [3, 3.5]])
    assert sc.robots == (RobotSpec(id="r1", start=(1.0, 8.0), range=5.0),)
    assert sc.optimizer == OptimizerSettings(
        algorithm="cao", iterations=300, L=21, N=30, T_h=10, c=0.2, eta=0.15, hybrid_spsa_steps=15
    )
    assert sc.sensor == SensorSettings(pose_noise=0.0, range_noise=0.0)
    assert sc.radius == 0.15
    assert sc.source == str(path)
    assert sc.text == OFFICE


def test_every_field_lands_off_its_default(tmp_path: Path) -> None:
    path = tmp_path / "office.toml"
    path.write_text(OFFICE_CHANGED)
    sc = load_scenario(path)
    assert sc.name == "office-b"
    assert sc.seed == 12
    assert len(sc.obstacles) == 2
    np.testing.assert_array_equal(sc.obstacles[1], [[10, 10], [12, 10], [11, 12]])
    assert sc.robots == (
        RobotSpec(id="scout", start=(1.5, 8.25), range=4.5),
        RobotSpec(id="r2", start=(20.0, 4.0), range=6.0),
    )
    assert sc.optimizer == OptimizerSettings(
        algorithm="hybrid", iterations=123, L=9, N=17, T_h=4, c=1.0, eta=0.4, hybrid_spsa_steps=7
    )
    # TOML integers given for float fields arrive as floats, and integers stay integers.
    assert type(sc.optimizer.c) is float and type(sc.robots[1].range) is float
    assert type(sc.optimizer.iterations) is int
    assert sc.sensor == SensorSettings(pose_noise=0.02, range_noise=0.03)
    assert sc.radius == 0.2
    assert sc.comm_radius == 7.5 and sc.mission().comm_radius == 7.5
    np.testing.assert_array_equal(sc.starts, [[1.5, 8.25], [20.0, 4.0]])
    np.testing.assert_array_equal(sc.ranges, [4.5, 6.0])


def test_defaults(tmp_path: Path) -> None:
    path = tmp_path / "warehouse.toml"
    path.write_text(
        "[environment]\nboundary = [[0, 0], [10, 0], [10, 10], [0, 10]]\n"
        "[[robots]]\nstart = [1, 1]\nrange = 3\n"
        "[[robots]]\nstart = [2, 1]\nrange = 3\n"
        "[[robots]]\nstart = [3, 1]\nrange = 4\n"
    )
    sc = load_scenario(path)
    assert sc.name == "warehouse"
    assert sc.seed == 0
    assert sc.obstacles == ()
    assert sc.optimizer == OptimizerSettings(
        algorithm="explore", iterations=300, L=21, N=30, T_h=10, c=0.2, eta=0.15, hybrid_spsa_steps=15
    )
    assert sc.sensor == SensorSettings(pose_noise=0.0, range_noise=0.0)
    assert sc.radius == 0.15
    assert sc.comm_radius == math.inf  # every robot hears every other
    assert sc.ids == ("r1", "r2", "r3")


def test_explicitly_closed_ring_is_the_same_polygon() -> None:
    open_ = parse_scenario("[environment]\nboundary = [[0,0],[10,0],[10,10],[0,10]]\n[[robots]]\nstart=[1,1]\nrange=3\n")
    closed = parse_scenario("[environment]\nboundary = [[0,0],[10,0],[10,10],[0,10],[0,0]]\n[[robots]]\nstart=[1,1]\nrange=3\n")
    np.testing.assert_array_equal(open_.boundary, closed.boundary)


BUILTINS = ("convex", "heterogeneous", "obstacles3", "obstacles4", "obstacles5")


def test_builtin_names() -> None:
    assert builtin_names() == sorted(BUILTINS)


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_loads(name: str) -> None:
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.source == f"builtin:{name}"
    assert len(sc.robots) >= 3
    mission = sc.mission()
    assert not hasattr(mission, "obstacles")  # the coordinator never sees the map
    assert 0 < mission.free_area <= float(np.ptp(sc.boundary[:, 0]) * np.ptp(sc.boundary[:, 1]))


def test_swarm_scenarios_lists_builtins(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["scenarios"]) == 0
    table, algorithms = capsys.readouterr().out.split("\n\n")
    assert [line.split()[0] for line in table.splitlines()[1:]] == sorted(BUILTINS)
    assert algorithms.startswith("installed algorithms (--algorithm): baseline, cao, ")

    assert cli.main(["scenarios", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == sorted(BUILTINS)
    by_name = {r["name"]: r for r in rows}
    assert by_name["obstacles5"]["robots"] == 5 and by_name["obstacles5"]["obstacles"] == 7
    assert by_name["heterogeneous"]["ranges"] == [3.0, 4.0, 5.0, 6.0]
    assert by_name["convex"]["free_area"] == 100.0


def test_two_problems_are_both_listed() -> None:
    text = "seed = true\n[environment]\nboundary = [[0,0],[10,0],[10,10],[0,10]]\n[[robots]]\nstart=[1,1]\nrange=3\n[optimizer]\nL = 20\n"
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text, source="two.toml")
    assert err.value.source == "two.toml"
    assert [p.split(":")[0] for p in err.value.problems] == ["seed", "optimizer.L"]
    assert str(err.value).startswith("two.toml: 2 problems:")


# --- bad files through the CLI ----------------------------------------------------------

ENV = "[environment]\nboundary = [[0, 0], [10, 0], [10, 10], [0, 10]]\n"
ROBOT = "[[robots]]\nstart = [1.0, 1.0]\nrange = 3.0\n"
VALID = ENV + ROBOT


def _env(boundary: str = "[[0, 0], [10, 0], [10, 10], [0, 10]]", obstacles: str = "[]") -> str:
    return f"[environment]\nboundary = {boundary}\nobstacles = {obstacles}\n"


def _robots(*robots: str) -> str:
    return "".join(f"[[robots]]\n{r}\n" for r in robots)


@dataclass(frozen=True)
class Bad:
    id: str
    text: str | None  # None: the file does not exist
    expect: tuple[str, ...]  # substrings of stderr, compared case-insensitively
    command: str = "coverage"
    args: tuple[str, ...] = ()


BAD = [
    Bad("unknown_top_level_key", 'colour = "red"\n' + VALID, ("colour", "unknown key")),
    Bad("unknown_key_in_section", VALID + "[optimizer]\niteration = 300\n", ("optimizer.iteration", "unknown key")),
    Bad("unknown_key_in_robot", ENV + _robots("start = [1.0, 1.0]\nrange = 3.0\nheading = 90"), ("robots[0].heading", "unknown key")),
    Bad(
        "string_range",
        ENV + _robots("start = [1.0, 1.0]\nrange = 3.0", 'start = [3.0, 1.0]\nrange = "five"'),
        ("robots[1].range", "string", "'five'"),
    ),
    Bad("float_iterations", VALID + "[optimizer]\niterations = 300.5\n", ("optimizer.iterations", "integer", "300.5")),
    Bad("boolean_seed", "seed = true\n" + VALID, ("seed", "boolean true")),
    Bad("string_point", ENV + _robots('start = ["a", 1.0]\nrange = 3.0'), ("robots[0].start[0]", "'a'")),
    Bad(
        "bow_tie_boundary",
        _env(boundary="[[0, 0], [10, 10], [10, 0], [0, 10]]") + ROBOT,
        ("environment.boundary", "self-intersect", "[[0, 0], [10, 10], [10, 0], [0, 10]]"),
    ),
    Bad(
        "collinear_boundary",
        _env(boundary="[[0, 0], [5, 0], [10, 0]]") + ROBOT,
        ("environment.boundary", "degenerate", "[[0, 0], [5, 0], [10, 0]]"),
    ),
    Bad(
        "zero_area_obstacle",
        _env(obstacles="[[[2, 2], [2, 2], [3, 3]]]") + ROBOT,
        ("environment.obstacles[0]", "degenerate", "[[2, 2], [2, 2], [3, 3]]"),
    ),
    Bad(
        "two_vertex_obstacle",
        _env(obstacles="[[[4, 4], [6, 6]]]") + ROBOT,
        ("environment.obstacles[0]", "at least 3 vertices", "got 2", "[[4, 4], [6, 6]]"),
    ),
    Bad(
        "obstacle_partly_outside",
        _env(obstacles="[[[2, 2], [3, 2], [3, 3]], [[8, 4], [12, 4], [12, 6], [8, 6]]]") + ROBOT,
        ("environment.obstacles[1]", "outside the boundary", "[[8, 4], [12, 4], [12, 6], [8, 6]]"),
    ),
    Bad(
        "obstacle_outside",
        _env(obstacles="[[[20, 20], [22, 20], [22, 22]]]") + ROBOT,
        ("environment.obstacles[0]", "outside the boundary", "[[20, 20], [22, 20], [22, 22]]"),
    ),
    Bad(
        "start_inside_obstacle",
        _env(obstacles="[[[4, 4], [6, 4], [6, 6], [4, 6]]]") + _robots("start = [1.0, 1.0]\nrange = 3", "start = [5.0, 5.5]\nrange = 3"),
        ("robots[1].start", "inside an obstacle", "[5.0, 5.5]"),
    ),
    Bad(
        "start_outside_boundary",
        ENV + _robots("start = [12.0, 5.0]\nrange = 3"),
        ("robots[0].start", "outside the boundary", "[12.0, 5.0]"),
    ),
    Bad("start_touching_wall", ENV + _robots("start = [0.1, 5.0]\nrange = 3"), ("robots[0].start", "[0.1, 5.0]", "robot.radius")),
    Bad(
        "robots_too_close",
        ENV + _robots("start = [1.0, 1.0]\nrange = 3", "start = [1.25, 1.0]\nrange = 3"),
        ("robots[1].start", "[1.25, 1.0]", "0.250 m", "twice robot.radius"),
    ),
    Bad(
        "robots_too_close_for_a_big_body",
        "[robot]\nradius = 0.6\n" + ENV + _robots("start = [2.0, 2.0]\nrange = 3", "start = [3.0, 2.0]\nrange = 3"),
        ("robots[1].start", "[3.0, 2.0]", "1.000 m", "(1.2)"),
    ),
    Bad("zero_range", ENV + _robots("start = [1.0, 1.0]\nrange = 0"), ("robots[0].range", "positive", "got 0")),
    Bad("negative_range", ENV + _robots("start = [1.0, 1.0]\nrange = -2.5"), ("robots[0].range", "positive", "-2.5")),
    Bad("even_L", VALID + "[optimizer]\nL = 20\n", ("optimizer.L", "odd", "20")),
    Bad("N_zero", VALID + "[optimizer]\nN = 0\n", ("optimizer.N", "at least 1", "got 0")),
    Bad(
        "wall_splits_free_space",
        _env(obstacles="[[[4.5, 0], [5.5, 0], [5.5, 10], [4.5, 10]]]") + ROBOT,
        ("environment.obstacles", "2 disconnected regions", "45.00"),
    ),
    Bad(
        "ring_of_obstacles_encloses_a_pocket",
        _env(
            obstacles="[[[3, 3], [7, 3], [7, 4], [3, 4]], [[3, 6], [7, 6], [7, 7], [3, 7]], "
            "[[3, 4], [4, 4], [4, 6], [3, 6]], [[6, 4], [7, 4], [7, 6], [6, 6]]]"
        )
        + ROBOT,
        ("environment.obstacles", "2 disconnected regions", "4.00"),
    ),
    Bad("unknown_algorithm", VALID + '[optimizer]\nalgorithm = "pso"\n', ("optimizer.algorithm", "'pso'", "(installed: baseline, cao, ")),
    Bad("invalid_toml", "seed = = 3\n" + VALID, ("not valid toml", "line 1")),
    Bad("missing_environment", "seed = 3\n" + ROBOT, ("environment", "missing")),
    Bad("missing_boundary", "[environment]\nobstacles = []\n" + ROBOT, ("environment.boundary", "missing")),
    Bad("missing_robots", ENV, ("robots", "missing")),
    Bad("empty_robots", "robots = []\n" + ENV, ("robots", "non-empty", "[]")),
    Bad("robot_missing_range", ENV + _robots("start = [1.0, 1.0]"), ("robots[0].range", "missing")),
    Bad(
        "duplicate_robot_id",
        ENV + _robots('id = "a"\nstart = [1.0, 1.0]\nrange = 3', 'id = "a"\nstart = [3.0, 1.0]\nrange = 3'),
        ("robots[1].id", "'a'", "already used by robots[0]"),
    ),
    Bad("bad_robot_id", ENV + _robots('id = "r 1"\nstart = [1.0, 1.0]\nrange = 3'), ("robots[0].id", "'r 1'")),
    Bad("negative_pose_noise", VALID + "[sensor]\npose_noise = -0.1\n", ("sensor.pose_noise", "non-negative", "-0.1")),
    Bad("nan_range_noise", VALID + "[sensor]\nrange_noise = nan\n", ("sensor.range_noise", "finite", "nan")),
    Bad("negative_radius", VALID + "[robot]\nradius = -0.1\n", ("robot.radius", "positive", "-0.1")),
    Bad("zero_comm_radius", VALID + "[robot]\ncomm_radius = 0\n", ("robot.comm_radius", "positive", "got 0")),
    Bad("nan_comm_radius", VALID + "[robot]\ncomm_radius = nan\n", ("robot.comm_radius", "finite", "nan")),
    Bad("two_problems", "seed = true\n" + VALID + "[optimizer]\nL = 20\n", ("2 problems", "seed:", "boolean true", "optimizer.L:", "20")),
    Bad(
        "three_problems_in_one_section",
        VALID + '[optimizer]\nalgorithm = "gd"\nN = -1\neta = -0.5\n',
        ("3 problems", "optimizer.algorithm", "'gd'", "optimizer.N", "-1", "optimizer.eta", "-0.5"),
    ),
    Bad("no_such_file", None, ("no such file", "built-in")),
    # The same kind of checks through `swarm sim`.
    Bad("sim_unknown_key", VALID + "[optimizer]\nsteps = 3\n", ("optimizer.steps", "unknown key"), command="sim"),
    Bad("sim_start_outside", ENV + _robots("start = [-1.0, 5.0]\nrange = 3"), ("robots[0].start", "[-1.0, 5.0]", "outside"), command="sim"),
    Bad("sim_negative_range_noise", VALID + "[sensor]\nrange_noise = -1\n", ("sensor.range_noise", "-1"), command="sim"),
    Bad("sim_iterations_override", VALID, ("--iterations", "at least 1", "got 0"), command="sim", args=("--iterations", "0")),
    # Limits: nothing a file says can end the process or escape where it should go.
    Bad("huge_L", VALID + "[optimizer]\nL = 10000001\n", ("optimizer.L", "at most 1001"), command="sim", args=("--iterations", "3")),
    Bad("huge_N", VALID + "[optimizer]\nN = 100000000\n", ("optimizer.N", "at most 100000"), command="sim", args=("--iterations", "3")),
    Bad("huge_range", ENV + _robots("start = [1.0, 1.0]\nrange = 1e300"), ("robots[0].range", "at most 1e+06"), command="sim", args=("--iterations", "3")),
    Bad("huge_eta", VALID + "[optimizer]\neta = 1e308\n", ("optimizer.eta", "at most 1e+06"), command="sim", args=("--iterations", "3")),
    Bad("deep_nesting", "a = " + "[" * 5000 + "]" * 5000 + "\n" + VALID, ("nested too deeply",), command="sim", args=("--iterations", "3")),
    Bad("huge_integer", "seed = " + "9" * 5000 + "\n" + VALID, ("not valid toml",), command="sim", args=("--iterations", "3")),
    Bad("long_name", 'name = "' + "n" * 5000 + '"\n' + VALID, ("name", "1-64 ascii"), command="sim", args=("--iterations", "3")),
    Bad("escaping_name", 'name = "../../etc"\n' + VALID, ("name", "'../../etc'"), command="sim", args=("--iterations", "3")),
    Bad("ansi_name", 'name = "a\\u001b[31mred"\n' + VALID, ("name",), command="sim", args=("--iterations", "3")),
    Bad("non_ascii_id", ENV + _robots('start = [1.0, 1.0]\nrange = 3.0\nid = "röbot"'), ("robots[0].id", "ascii"), command="sim", args=("--iterations", "3")),
    Bad("reserved_id", ENV + _robots('start = [1.0, 1.0]\nrange = 3.0\nid = "coordinator"'), ("robots[0].id", "reserved"), command="sim", args=("--iterations", "3")),
    Bad("long_id", ENV + _robots(f'start = [1.0, 1.0]\nrange = 3.0\nid = "{"r" * 65}"'), ("robots[0].id", "1-64"), command="sim", args=("--iterations", "3")),
    Bad("too_many_robots", ENV + _robots(*["start = [1.0, 1.0]\nrange = 3.0"] * 1025), ("robots", "at most 1024"), command="sim", args=("--iterations", "3")),
    Bad("too_many_vertices", _env(boundary="[" + ", ".join(f"[{5 + 4 * __import__('math').cos(k / 800):.6f}, {5 + 4 * __import__('math').sin(k / 800):.6f}]" for k in range(5000)) + "]") + ROBOT, ("environment", "at most 4096"), command="sim", args=("--iterations", "3")),
    Bad("huge_range_noise", VALID + "[sensor]\nrange_noise = 1000\n", ("sensor.range_noise", "at most 1 m"), command="sim", args=("--iterations", "3")),
    Bad("seed_too_big", "seed = 18446744073709551616\n" + VALID, ("seed", "2^63"), command="sim", args=("--iterations", "3")),
    Bad("negative_seed_override", VALID, ("--seed", "got -1"), command="sim", args=("--iterations", "3", "--seed", "-1")),
]


ELAPSED: dict[str, float] = {}  # case id -> wall seconds its process took


def _one_gib() -> None:
    resource.setrlimit(resource.RLIMIT_DATA, (1 << 30, 1 << 30))


@pytest.fixture(scope="module")
def cli_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, subprocess.CompletedProcess[str]]]:
    """Every BAD case run once, all processes started together, each within 1 GiB of data.

    The limit is the issue's: a bad file must be refused before it costs memory (an
    over-limit allocation fails with MemoryError, a traceback, and the test says so).
    Each run's wall time goes to ``ELAPSED``.
    """
    root = tmp_path_factory.mktemp("bad_scenarios")
    started: dict[str, tuple[Path, subprocess.Popen[str]]] = {}
    done: dict[str, tuple[Path, subprocess.CompletedProcess[str]]] = {}
    began: dict[str, float] = {}
    width = max(2, os.cpu_count() or 2)  # more only thrashes the interpreters' start-up

    def reap(cid: str) -> None:
        path, proc = started[cid]
        out, err = proc.communicate(timeout=120)
        ELAPSED[cid] = time.monotonic() - began[cid]
        done[cid] = (path, subprocess.CompletedProcess(proc.args, proc.returncode, out, err))

    try:
        for case in BAD:
            if len(started) - len(done) >= width:
                reap(next(cid for cid in started if cid not in done))
            path = root / f"{case.id}.toml"
            if case.text is not None:
                path.write_text(case.text)
            argv = [sys.executable, "-m", "swarm", case.command, str(path), *case.args]
            if case.command == "sim":
                argv += ["--out", str(root / f"{case.id}-out"), "--quiet"]
            began[case.id] = time.monotonic()
            started[case.id] = (
                path,
                subprocess.Popen(argv, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_one_gib),
            )
        for cid in started:
            if cid not in done:
                reap(cid)
        return done
    finally:
        for _, proc in started.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_enough_distinct_bad_cases() -> None:
    assert len({c.id for c in BAD}) == len(BAD) >= 15
    assert len({c.text for c in BAD}) >= 15


@pytest.mark.parametrize("case", BAD, ids=[c.id for c in BAD])
def test_bad_scenario_exits_2_naming_file_field_and_value(
    case: Bad, cli_runs: dict[str, tuple[Path, subprocess.CompletedProcess[str]]]
) -> None:
    path, run = cli_runs[case.id]
    assert run.returncode == 2, (run.stdout, run.stderr)
    assert "Traceback" not in run.stderr
    assert run.stdout == ""
    assert str(path) in run.stderr
    assert run.stderr.startswith(f"swarm {case.command}: error: ")
    for text in case.expect:
        assert text.lower() in run.stderr.lower(), f"{text!r} not in:\n{run.stderr}"
    assert not (path.parent / f"{case.id}-out").exists()  # nothing written for a bad scenario
    assert ELAPSED[case.id] < 10.0, f"refused only after {ELAPSED[case.id]:.1f} s"
