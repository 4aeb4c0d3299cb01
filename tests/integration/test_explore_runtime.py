"""The map-free explore controller over real processes: the J of ``swarm sim`` bit for bit, verified on replay."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest

from logs.replay import parse_run
from swarm.app.sim import simulate
from swarm.domain.scenario import SensorSettings, load_scenario

pytestmark = pytest.mark.integration


def test_explore_run_is_sim_bit_for_bit_and_replay_verifies(cli, tmp_path: Path) -> None:
    # With pose and range noise, so the learned map is built from imperfect polygons.
    toml = tmp_path / "noisy3.toml"
    toml.write_text(load_scenario("obstacles3").text + "\n[sensor]\npose_noise = 0.05\nrange_noise = 0.05\n")
    sc = load_scenario(toml)  # the file the processes load, so sim and run start from one scenario
    assert sc.sensor == SensorSettings(0.05, 0.05)
    out = tmp_path / "run"
    run = cli.run("run", str(toml), "--algorithm", "explore", "--iterations", "120", "--seed", "2", "--out", str(out), "--quiet", timeout=600)
    assert run.returncode == 0, run.stderr
    summary = json.loads((out / "summary.json").read_text())
    sim = simulate(sc.replace(algorithm="explore", iterations=120, seed=2))
    assert summary["J"] == sim.J  # the measured J, from noisy polygons sensed at the true positions, step by step
    assert sim.J_true[-1] > sim.J_true[0] + 0.2
    check = cli.run("replay", str(out / "run.mcap"), "--check", timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr
    assert check.stdout.strip() == "verified 120 steps"


def test_explore_keeps_covering_when_a_robot_dies_and_replay_verifies_across_the_team_change(cli, swarm_run) -> None:
    with swarm_run("obstacles5", algorithm="explore", iterations=90, seed=1, step_timeout=10) as swarm:
        swarm.wait_for_step(30)
        swarm.signal_robot("r3", signal.SIGKILL)
        summary = swarm.wait()
    log = parse_run(swarm.recording())
    lost = [e for e in log.events if e.kind == "lost" and e.source == "coordinator"]
    assert [e.robot_id for e in lost] == ["r3"]
    assert log.steps == list(range(90))
    assert all("r3" not in log.targets[j].robot_ids for j in range(lost[0].step + 1, 90))
    assert summary["J"][-1] > summary["J"][0]
    check = cli.run("replay", str(swarm.mcap_path), "--check", timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr
    assert check.stdout.strip() == "verified 90 steps"
