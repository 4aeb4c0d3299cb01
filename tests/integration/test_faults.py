"""Fault injection against real processes, asserted on the recorded MCAP and the summary."""

import signal
import time

import pytest

from logs.replay import parse_run
from swarm.app.sim import simulate
from swarm.domain.scenario import load_scenario

from _procs import pid_alive, swarm_children_of, wait_until

pytestmark = pytest.mark.integration


def _events(swarm, kind):
    return [e for e in parse_run(swarm.recording()).events if e.kind == kind]


def test_a_robot_killed_mid_run_is_lost_and_the_run_completes(swarm_run):
    with swarm_run("convex", iterations=80, seed=1, step_timeout=10) as swarm:
        swarm.wait_for_step(20)
        pid = swarm.robot_pid("r2")
        before = swarm.step  # the newest step decided when the kill is sent
        swarm.signal_robot("r2", signal.SIGKILL)
        summary = swarm.wait()
    assert not pid_alive(pid)
    log = parse_run(swarm.recording())
    lost = [e for e in log.events if e.kind == "lost"]
    assert [(e.robot_id, e.source) for e in lost] == [("r2", "coordinator")]
    k = lost[0].step
    # Lost after the kill (the test's view of the newest step may lag the coordinator's under
    # load, so no upper bound from it), at the first step it sent no state for, or at its last
    # one: a state sent just before the kill may arrive after its liveliness token is gone,
    # and the coordinator then drops the robot from that step already.
    last = max(j for j, states in log.states.items() if "r2" in states)
    assert before <= k and last <= k <= last + 1, (before, k, last)
    # Every step was decided, r2 in the team before it was lost and not after.
    assert log.steps == list(range(80))
    assert all("r2" in log.targets[j].robot_ids for j in range(k))
    assert all(log.targets[j].robot_ids == ("r1", "r3", "r4") for j in range(k + 1, 80))
    # J kept being computed, from the three robots alive, and the log says when coverage dropped.
    assert len(summary["J"]) == 80 and summary["J"][-1] > 0.5
    assert any(p["id"] == "r2" and p["exit"] == -signal.SIGKILL for p in summary["processes"])


def test_a_robot_that_hangs_is_dropped_then_readmitted_and_its_late_messages_are_dropped(swarm_run):
    import time

    iterations = 4000  # long enough for r3 to reconnect and be re-admitted before the end
    with swarm_run("convex", iterations=iterations, seed=2, step_timeout=2) as swarm:
        swarm.wait_for_step(10)
        swarm.signal_robot("r3", signal.SIGSTOP)
        time.sleep(3.0)  # longer than the step timeout and the 1 s liveliness lease
        stopped_at = swarm.step
        swarm.signal_robot("r3", signal.SIGCONT)
        swarm.wait_for_event("joined", "r3", timeout=60)
        summary = swarm.wait()
    log = parse_run(swarm.recording())
    gone = [e for e in log.events if e.kind in ("lost", "stale") and e.robot_id == "r3"]
    back = [e for e in log.events if e.kind == "joined" and e.robot_id == "r3" and e.source == "coordinator"]
    assert gone and back, [(e.kind, e.robot_id, e.step) for e in log.events]
    assert gone[0].step <= stopped_at < back[0].step
    assert "r3" not in log.targets[back[0].step - 1].robot_ids
    assert all("r3" in log.targets[j].robot_ids for j in range(back[0].step, iterations))
    assert len(summary["J"]) == iterations


def test_a_robot_rejoins_and_the_team_grows_again(swarm_run):
    with swarm_run("convex", iterations=300, seed=3, step_timeout=10) as swarm:
        swarm.wait_for_step(10)
        swarm.signal_robot("r4", signal.SIGKILL)
        swarm.wait_for_step(30)
        swarm.rejoin("r4")
        summary = swarm.wait()
    log = parse_run(swarm.recording())
    lost = [e.step for e in log.events if e.kind == "lost" and e.robot_id == "r4"]
    joined = [e.step for e in log.events if e.kind == "joined" and e.robot_id == "r4" and e.source == "coordinator"]
    assert len(lost) == 1 and len(joined) == 1 and lost[0] < 31 <= joined[0] < 300
    assert log.targets[joined[0] - 1].robot_ids == ("r1", "r2", "r3")
    assert log.targets[joined[0]].robot_ids == ("r1", "r2", "r3", "r4")
    # The fourth robot adds coverage again after it is back (it restarts from its start corner).
    assert summary["J"][-1] > max(summary["J"][lost[0] + 1 : joined[0]])


def test_robots_hold_when_the_coordinator_dies_and_a_resumed_one_continues_the_same_run(cli, tmp_path):
    import time

    import numpy as np

    from swarm.app.launcher import free_port
    from swarm.domain.scenario import load_scenario
    from swarm.app.sim import simulate
    from transport import keys
    from transport.messages import Event, RobotState, Targets
    from transport.zenoh_bus import ZenohBus, ZenohOptions

    port, run = free_port(), "resume"
    hub = f"tcp/127.0.0.1:{port}"
    common = ["convex", "--iterations", "200", "--seed", "1", "--run-id", run]
    mcap = tmp_path / "run.mcap"
    recorder = cli.start("record", *common, "--out", str(mcap), "--listen", hub, "--until-done", "4")
    steps, events, states = [], [], []
    with ZenohBus(ZenohOptions(connect=[hub])) as bus:
        bus.subscribe(keys.targets(run), lambda k, p: steps.append(Targets.from_msgpack(p).step))
        bus.subscribe(keys.events(run), lambda k, p: events.append(Event.from_msgpack(p)))
        bus.subscribe(keys.robot_states(run), lambda k, p: states.append(RobotState.from_msgpack(p)))
        coordinator = cli.start("coordinator", *common, "--connect", hub, "--wait-for", "recorder")
        robots = [cli.start("robot", *common, "--id", rid, "--connect", hub, "--wait-for", "coordinator,recorder") for rid in ("r1", "r2", "r3", "r4")]
        deadline = time.monotonic() + 120
        while not steps or steps[-1] < 60:
            assert time.monotonic() < deadline, "the run did not reach step 60"
            time.sleep(0.01)
        coordinator.popen.send_signal(signal.SIGKILL)
        coordinator.wait(10)
        deadline = time.monotonic() + 10
        while len({e.source for e in events if e.kind == "waiting"}) < 4:
            assert time.monotonic() < deadline, [(e.source, e.kind) for e in events]
            time.sleep(0.01)
        held = len(states)
        time.sleep(1.0)  # robots hold: nothing moves, nothing new is sensed
        assert len(states) == held
        resumed = cli.start("coordinator", *common, "--connect", hub, "--wait-for", "recorder", "--resume", str(mcap))
        assert resumed.wait(120) == 0, resumed.stderr
        assert "resuming at step" in resumed.stdout
        for r in robots:
            assert r.wait(60) == 0, r.stderr
        assert recorder.wait(60) == 0, recorder.stderr
    from logs.replay import parse_run
    from logs.reader import read_recording

    log = parse_run(read_recording(mcap))
    assert log.steps == list(range(200))
    J = [log.targets[k].J for k in log.steps]
    # The resumed coordinator continued exactly where the dead one stopped: same J as one uninterrupted run.
    faults = [(e.kind, e.robot_id, e.step) for e in log.events if e.source == "coordinator" and e.kind not in ("ready", "done")]
    assert J == simulate(load_scenario("convex").replace(iterations=200, seed=1)).J, (resumed.stdout, faults, max(steps))
    assert np.isfinite(J).all()


def test_a_killed_recorder_leaves_a_readable_file_missing_at_most_about_a_second(swarm_run, cli):
    import time

    from logs.reader import read_recording

    with swarm_run("convex", iterations=100000, seed=1, step_timeout=10) as swarm:
        swarm.wait_for_step(30)
        time.sleep(1.5)
        kill_ns = time.time_ns()
        swarm.signal_process("recorder", signal.SIGKILL)
        time.sleep(0.5)
        assert swarm.step > 30  # the swarm goes on without its recorder
        path = swarm.mcap_path
    rec = read_recording(path)
    assert not rec.complete
    last = max(m.log_time for m in rec.messages)
    assert kill_ns - last < 1.0e9, f"lost {(kill_ns - last) / 1e9:.2f} s of traffic"
    res = cli.run("replay", str(path))
    assert res.returncode == 0, res.stderr
    assert "cut short" in res.stdout and f"recovered {len(rec.messages)} messages" in res.stdout + res.stderr


def test_rejoining_a_finished_run_is_refused_at_once(swarm_run):
    from swarm.app.launcher import LaunchError

    with swarm_run("convex", iterations=5, seed=1) as swarm:
        deadline = time.monotonic() + 120
        while not any(e.kind == "done" and e.source == "coordinator" for e in swarm.events()):
            assert time.monotonic() < deadline, "the coordinator never finished"
            time.sleep(0.05)
        t0 = time.monotonic()
        with pytest.raises(LaunchError, match="the run is over"):
            swarm.rejoin("r2")
        assert time.monotonic() - t0 < 5.0
        swarm.wait()


def _recorded_steps(path) -> int:
    """How many steps the (live) recording has targets for, 0 while nothing whole is written."""
    from logs.reader import stream_recording
    from logs.replay import progress_of
    from swarm.domain.errors import LogError

    try:
        return progress_of(stream_recording(path)).next_step
    except LogError:
        return 0


def _coordinator_pids(launcher_pid: int) -> list[int]:
    pids = []
    for pid in swarm_children_of(launcher_pid):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:
            continue  # gone meanwhile
        if b"coordinator" in argv:
            pids.append(pid)
    return pids


def test_swarm_run_resumes_its_killed_coordinator_from_the_recording_and_the_run_is_swarm_sims(cli, tmp_path):
    import json
    import os

    from swarm.app.sim import simulate
    from swarm.domain.scenario import load_scenario

    out = tmp_path / "D"
    run = cli.start("run", "convex", "--iterations", "150", "--seed", "1", "--out", str(out))  # secure: certificates in D/certs
    wait_until(lambda: _recorded_steps(out / "run.mcap") >= 40 or run.poll() is not None, 120, "step 40 in the recording")
    [pid] = _coordinator_pids(run.pid)
    os.kill(pid, signal.SIGKILL)
    assert run.wait(180) == 0, run.stderr
    assert "mutual TLS" in run.stderr
    summary = json.loads((out / "summary.json").read_text())
    [resume] = summary["resumed"]
    assert (resume["cause"], resume["exit"], resume["pid"]) == ("SIGKILL", -signal.SIGKILL, pid)
    assert 40 <= resume["step"] < 150
    said = [line for line in run.stderr.splitlines() if "resuming it from" in line]
    assert len(said) == 1 and f"the coordinator (pid {pid}) was killed by SIGKILL" in said[0] and f"at step {resume['step']}" in said[0], run.stderr
    assert "resuming at step" in (out / "logs" / "coordinator-coordinator.1.log").read_text()
    assert [p["role"] for p in summary["processes"]].count("coordinator") == 2
    # The resumed coordinator continued the same run: J is exactly swarm sim's, nobody was lost.
    assert summary["J"] == simulate(load_scenario("convex").replace(iterations=150, seed=1)).J
    assert summary["faults"] == [] and summary["recording_complete"]
    check = cli.run("replay", str(out / "run.mcap"), "--check")
    assert check.returncode == 0, check.stdout + check.stderr
    assert check.stdout.strip() == "verified 150 steps"


def test_a_coordinator_killed_before_it_decided_a_step_is_replaced_by_a_new_one_that_starts_the_run(cli, tmp_path):
    """Nothing to resume from: the recording holds no targets yet, so the launcher starts a coordinator afresh
    (not ``--resume``, which would refuse a recording without targets) and the run is swarm sim's."""
    import json
    import os

    out = tmp_path / "D"
    run = cli.start("run", "convex", "--iterations", "40", "--seed", "1", "--out", str(out))
    wait_until(lambda: _coordinator_pids(run.pid) or run.poll() is not None, 60, "the coordinator to start")
    [pid] = _coordinator_pids(run.pid)
    assert _recorded_steps(out / "run.mcap") == 0  # it is still starting: the robots take longer
    os.kill(pid, signal.SIGKILL)
    assert run.wait(180) == 0, run.stderr
    summary = json.loads((out / "summary.json").read_text())
    [death] = summary["resumed"]
    assert (death["step"], death["cause"], death["pid"]) == (0, "SIGKILL", pid)
    assert "starting a new one (no step decided yet)" in run.stderr, run.stderr
    assert "resuming at step" not in (out / "logs" / "coordinator-coordinator.1.log").read_text()
    assert summary["J"] == simulate(load_scenario("convex").replace(iterations=40, seed=1)).J
    check = cli.run("replay", str(out / "run.mcap"), "--check")
    assert check.returncode == 0 and check.stdout.strip() == "verified 40 steps", check.stdout + check.stderr


def test_a_coordinator_that_keeps_dying_is_resumed_a_bounded_number_of_times_then_the_run_aborts(cli, tmp_path):
    import json
    import os

    from swarm.app.launcher import MAX_RESUMES

    out = tmp_path / "D"
    run = cli.start("run", "convex", "--iterations", "100000", "--seed", "1", "--out", str(out))
    wait_until(lambda: _recorded_steps(out / "run.mcap") >= 5 or run.poll() is not None, 120, "step 5 in the recording")
    killed: list[int] = []
    children: set[int] = set()
    deadline = time.monotonic() + 120
    while run.poll() is None:
        assert time.monotonic() < deadline, f"still running after {len(killed)} coordinators killed:\n{run.stderr}"
        children.update(swarm_children_of(run.pid))
        for pid in _coordinator_pids(run.pid):
            if pid not in killed:  # every new one dies at once, most before they are even on the bus
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
        time.sleep(0.02)
    assert run.wait(30) == 2, run.stderr
    assert len(killed) == MAX_RESUMES + 1, (killed, run.stderr)
    assert f"the coordinator died {MAX_RESUMES + 1} times, giving up after {MAX_RESUMES} resumes" in run.stderr
    assert "Traceback" not in run.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert "giving up" in summary["aborted"]
    assert [r["pid"] for r in summary["resumed"]] == killed[:MAX_RESUMES]
    assert all(r["cause"] == "SIGKILL" for r in summary["resumed"])
    assert len(summary["J"]) >= 5
    # Every process the launcher started is gone: robots, recorder, every coordinator.
    assert children >= set(killed)
    wait_until(lambda: not any(pid_alive(p) for p in children), 10, "every child to be reaped")


def test_a_done_the_launcher_never_heard_is_read_from_the_recording(swarm_run, monkeypatch):
    # A launcher stopped (SIGSTOP) while the coordinator said "done" used to wait out the
    # whole run's budget (hours) after every child had exited. Here the event is lost.
    from swarm.app.launcher import Launcher

    handle = Launcher._handle

    def deaf(self, item):
        ev = handle(self, item)
        return None if ev is not None and ev.kind == "done" and ev.source == "coordinator" else ev

    monkeypatch.setattr(Launcher, "_handle", deaf)
    iterations = 40
    with swarm_run("convex", iterations=iterations, seed=1, step_timeout=600) as swarm:
        t0 = time.monotonic()
        summary = swarm.wait()
        took = time.monotonic() - t0
    assert took < 120, took  # not the budget of 600 s x 42 steps
    assert summary["J"] == simulate(load_scenario("convex").replace(iterations=iterations, seed=1)).J
    assert all(p["exit"] == 0 for p in summary["processes"])
