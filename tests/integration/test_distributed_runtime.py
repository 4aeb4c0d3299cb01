"""The distributed variant over real processes: robots that decide for themselves, a monitor that only measures.

Every test starts ``swarm run --distributed`` (or its processes) over real Zenoh
sessions on loopback and asserts on what the recorder wrote.
"""

from __future__ import annotations

import json
import signal
import statistics
from pathlib import Path

import pytest

from logs.reader import read_recording
from logs.replay import parse_run
from swarm.app.sim import simulate_distributed
from swarm.domain.scenario import load_scenario

pytestmark = pytest.mark.integration

EIGHT = """
name = "eight"
seed = 4

[environment]
boundary = [[0, 0], [16, 0], [16, 12], [0, 12]]
obstacles = [[[5, 3], [7, 3], [7, 5], [5, 5]], [[10, 6], [12, 6], [12, 9], [10, 9]], [[3, 8], [5, 8], [5, 9], [3, 9]]]

[optimizer]
algorithm = "cao"

[[robots]]
start = [0.6, 0.6]
range = 3.0
[[robots]]
start = [1.4, 0.6]
range = 3.0
[[robots]]
start = [2.2, 0.6]
range = 2.5
[[robots]]
start = [0.6, 1.4]
range = 2.5
[[robots]]
start = [1.4, 1.4]
range = 3.0
[[robots]]
start = [2.2, 1.4]
range = 2.0
[[robots]]
start = [0.6, 2.2]
range = 2.0
[[robots]]
start = [1.4, 2.2]
range = 3.0
"""


def _decision_times(path: Path) -> dict[str, dict[int, int]]:
    """Per robot, per step: when the recorder received its decision, ns."""
    from transport import keys

    out: dict[str, dict[int, int]] = {}
    for m in read_recording(path).messages:
        rid = keys.parse_decision(m.topic)
        if rid is not None:
            out.setdefault(rid, {})[len(out.get(rid, {}))] = m.log_time  # a robot's decisions arrive in step order
    return out


def test_a_lockstep_distributed_run_is_swarm_sim_distributed_bit_for_bit_and_replay_verifies(cli, tmp_path):
    out = tmp_path / "run"
    res = cli.run("run", "obstacles5", "--distributed", "--lockstep", "--iterations", "80", "--seed", "2", "--out", str(out), "--quiet", timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    sim = simulate_distributed(load_scenario("obstacles5").replace(algorithm="cao", iterations=80, seed=2))
    assert summary["J"] == sim.J
    assert summary["algorithm"] == "cao" and summary["distributed"] == {"lockstep": True}
    log = parse_run(read_recording(out / "run.mcap"))
    assert not log.targets  # no coordinator decided anything
    assert sorted(log.decisions) == ["r1", "r2", "r3", "r4", "r5"] and all(sorted(d) == list(range(79)) for d in log.decisions.values())
    assert all(u == k for d in log.decisions.values() for k, dec in d.items() for _, u in dec.used)  # lockstep: same-step states only
    check = cli.run("replay", str(out / "run.mcap"), "--check", timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr
    assert check.stdout.strip() == "verified 395 decisions of 5 robots and the J of 80 steps"
    # The figure and the Foxglove export read a distributed recording too (the monitor's J, the robots' own targets).
    fig = cli.run("report", str(out / "run.mcap"), "-o", str(tmp_path / "fig.png"), timeout=300)
    assert fig.returncode == 0 and (tmp_path / "fig.png").stat().st_size > 10_000, fig.stderr
    export = cli.run("replay", str(out / "run.mcap"), "--export-foxglove", str(tmp_path / "fx.mcap"), timeout=300)
    assert export.returncode == 0, export.stderr
    scenes = [m for m in read_recording(tmp_path / "fx.mcap").messages if m.topic == "/scene"]
    assert len(scenes) >= 80


def test_killing_two_of_eight_robots_does_not_slow_the_others_and_replay_verifies(cli, swarm_run, tmp_path):
    toml = tmp_path / "eight.toml"
    toml.write_text(EIGHT)
    with swarm_run(str(toml), iterations=400, distributed=True) as swarm:
        swarm.wait_for_step(150)
        swarm.signal_robot("r2", signal.SIGKILL)
        swarm.signal_robot("r7", signal.SIGKILL)
        summary = swarm.wait()
    assert len(summary["J"]) == 400
    times = _decision_times(swarm.mcap_path)
    killed = max(max(times["r2"]), max(times["r7"]))
    assert killed < 399 and len(times["r1"]) == 399  # the killed stopped early, the others went to the end
    kill_ns = max(times["r2"][max(times["r2"])], times["r7"][max(times["r7"])])
    for rid in ("r1", "r3", "r4", "r5", "r6", "r8"):
        t = times[rid]
        steps = sorted(t)
        before = [t[b] - t[a] for a, b in zip(steps, steps[1:]) if t[b] < kill_ns][-100:]
        after = [t[b] - t[a] for a, b in zip(steps, steps[1:]) if t[a] > kill_ns + 1e9][:100]  # from 1 s after the kill
        assert len(before) >= 50 and len(after) >= 50, (rid, len(before), len(after))
        # The median step period: the same or shorter (six robots share the cores that eight did).
        assert statistics.median(after) <= 1.25 * statistics.median(before), (rid, statistics.median(before), statistics.median(after))
    log = parse_run(swarm.recording())
    # A dead robot's token goes at once: from then on (give it half a second) nobody uses its last state.
    late = [(rid, k) for rid, d in log.decisions.items() for k, dec in d.items() if times[rid][k] > kill_ns + 5e8 and {"r2", "r7"} & {j for j, _ in dec.used}]
    assert not late, late[:5]
    check = cli.run("replay", str(swarm.mcap_path), "--check", timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr
    assert check.stdout.startswith("verified ") and "decisions of 8 robots" in check.stdout


def test_the_run_goes_on_when_the_monitor_dies_and_a_rejoining_robot_is_heard(cli, swarm_run):
    with swarm_run("convex", iterations=400, seed=3, distributed=True) as swarm:
        swarm.wait_for_step(60)
        swarm.signal_process("coordinator", signal.SIGKILL)  # the monitor
        swarm.signal_robot("r4", signal.SIGKILL)
        swarm.rejoin("r4")
        summary = swarm.wait()
    log = parse_run(swarm.recording())
    assert max(log.coverage) < 399  # the monitor died early ...
    assert len(summary["J"]) == 400  # ... and the summary measured the rest from the recorded states
    joined = [e.step for e in log.events if e.kind == "joined" and e.source == "r4"]
    assert len(joined) == 1
    assert max(log.decisions["r4"]) == 398  # the new r4 went to the end
    heard = [k for k, d in log.decisions["r1"].items() if k > joined[0] and any(j == "r4" and s >= joined[0] for j, s in d.used)]
    assert heard, "r1 never used the rejoined r4's states"
    check = cli.run("replay", str(swarm.mcap_path), "--check", timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr


def test_a_frozen_robot_is_aged_out_and_on_waking_takes_up_the_teams_pace(cli, swarm_run, tmp_path):
    import time

    toml = tmp_path / "eight.toml"
    toml.write_text(EIGHT)
    with swarm_run(str(toml), iterations=600, distributed=True) as swarm:
        swarm.wait_for_step(100)
        swarm.signal_robot("r5", signal.SIGSTOP)
        t_stop = time.time_ns()
        time.sleep(3.0)
        swarm.signal_robot("r5", signal.SIGCONT)
        t_cont = time.time_ns()
        summary = swarm.wait()
    assert len(summary["J"]) == 600
    times = _decision_times(swarm.mcap_path)
    for rid in ("r1", "r2", "r8"):
        # Once r5 was aged out (max age 1 s), the others went on at their pace.
        during = [t for t in times[rid].values() if t_stop + 1.5e9 < t < t_cont]
        assert len(during) > 20, (rid, len(during))
    log = parse_run(swarm.recording())
    stale = [e for e in log.events if e.kind == "stale" and e.source == "r5"]
    assert len(stale) == 1, stale  # it woke up behind, and skipped to the team's step
    woke = min(k for k in log.decisions["r5"] if k >= stale[0].step)
    assert any(len(log.decisions["r5"][k].used) == 7 for k in range(woke, woke + 20) if k in log.decisions["r5"])  # it hears everyone again
    check = cli.run("replay", str(swarm.mcap_path), "--check", timeout=300)
    # Waking, r5 may decide a few steps before its link is back, or find a state it sent as it
    # was stopped never arrived: those are lost, and the check says so by name rather than
    # passing or failing on something else.
    lost = ("robot r5: its decisions of steps ", "robot r5, step ")
    assert check.returncode == 0 or (any(m in check.stdout for m in lost) and "cannot be re-derived" in check.stdout), check.stdout + check.stderr
