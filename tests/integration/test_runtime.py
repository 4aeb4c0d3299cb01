"""`swarm run` as a user runs it: real processes over real Zenoh on loopback, asserted on the MCAP."""

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from swarm.domain.scenario import load_scenario
from swarm.app.sim import simulate
from transport.messages import Event, RobotState, Targets, decode

from _procs import pid_alive, swarm_children_of, wait_until

pytestmark = pytest.mark.integration


def test_run_exits_0_and_writes_mcap_and_summary(convex150):
    proc, out = convex150
    assert proc.returncode == 0, proc.stderr
    assert (out / "run.mcap").stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["J"]) == 150
    roles = sorted(p["role"] for p in summary["processes"])
    assert roles == ["coordinator", "recorder", "robot", "robot", "robot", "robot"]
    pids = [p["pid"] for p in summary["processes"]]
    assert len(set(pids)) == 6 and os.getpid() not in pids
    assert all(p["exit"] == 0 for p in summary["processes"])
    assert not [pid for pid in pids if pid_alive(pid)], "a child of swarm run survived it"


def test_run_reproduces_sim_exactly(convex150):
    _, out = convex150
    summary = json.loads((out / "summary.json").read_text())
    sim = simulate(load_scenario("convex").replace(iterations=150, seed=1))
    np.testing.assert_allclose(summary["J"], sim.J, rtol=0, atol=1e-9)
    np.testing.assert_allclose(summary["positions"], sim.positions, rtol=0, atol=1e-9)


def test_mcap_has_one_state_per_robot_per_step_and_the_scenario(convex150):
    _, out = convex150
    with open(out / "run.mcap", "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        states: dict[int, list[str]] = {}
        targets: dict[int, int] = {}
        events = []
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "msgpack"
            if channel.metadata["type"] == "liveliness":
                continue
            msg = decode(message.data)
            if isinstance(msg, RobotState):
                assert channel.topic.endswith(f"/robot/{msg.robot_id}/state")
                assert schema.encoding == "jsonschema" and schema.name == "swarm.RobotState"
                states.setdefault(msg.step, []).append(msg.robot_id)
                assert message.publish_time == msg.t_ns
            elif isinstance(msg, Targets):
                targets[msg.step] = targets.get(msg.step, 0) + 1
            elif isinstance(msg, Event):
                events.append((msg.source, msg.kind))
    assert sorted(states) == list(range(150))
    assert all(sorted(ids) == ["r1", "r2", "r3", "r4"] for ids in states.values())
    assert targets == {k: 1 for k in range(150)}
    assert ("coordinator", "done") in events
    assert sorted(s for s, k in events if k == "done" and s != "coordinator") == ["r1", "r2", "r3", "r4"]
    assert load_scenario("convex").text == meta["scenario"]["toml"]
    assert meta["run"]["seed"] == "1"


def test_ctrl_c_stops_every_process(cli, tmp_path):
    proc = cli.start("run", "convex", "--iterations", "100000", "--out", str(tmp_path / "D"))
    proc.wait_for_output("step 1/", 120)  # in the step loop
    children = [int(p) for p in subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()]
    assert len(children) == 6
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does to the foreground job
    try:
        proc.wait(60)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGUSR1)  # every thread's stack, to say where it hangs
        time.sleep(2.0)
        pytest.fail(f"the launcher did not exit within 60 s of SIGINT; its stderr:\n{proc.stderr}")
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr
    wait_until(lambda: not any(pid_alive(p) for p in children), 10, "children to be gone")


@pytest.mark.parametrize("delay", [0.0, 3.0])
def test_sigterm_to_every_process_at_once_leaves_a_complete_recording(cli, tmp_path, delay):
    # A shutdown by a supervisor (systemd, a container runtime): SIGTERM to the launcher and
    # every child together; the launcher's own stop signal then races the recorder's.
    proc = cli.start("run", "convex", "--iterations", "100000", "--out", str(tmp_path / "D"))
    proc.wait_for_output("step 1/", 120)
    time.sleep(delay)  # at the first step, and a few hundred steps on
    children = [int(p) for p in subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()]
    assert len(children) == 6
    for pid in [proc.pid, *children]:
        os.kill(pid, signal.SIGTERM)
    proc.wait(60)
    assert proc.returncode == 130 and "Traceback" not in proc.stderr, proc.stderr
    wait_until(lambda: not any(pid_alive(p) for p in children), 15, "children to be gone")
    from logs.reader import read_recording

    rec = read_recording(tmp_path / "D" / "run.mcap")  # raises on any damaged record or CRC
    assert rec.complete, "the recording has no summary and footer"
    assert sum(1 for m in rec.messages if m.kind == "targets") > 0


def test_a_coordinator_that_dies_is_resumed_and_nothing_survives_the_run_stopped_then(cli, tmp_path):
    # Dying coordinators are resumed (tests/integration/test_faults.py); here the run is then stopped.
    proc = cli.start("run", "convex", "--iterations", "100000", "--out", str(tmp_path / "D"))
    proc.wait_for_output("step 1/", 120)
    children = [int(p) for p in subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()]

    def coordinators() -> list[int]:
        found = []
        for p in swarm_children_of(proc.pid):
            try:
                if b"\0coordinator\0" in Path(f"/proc/{p}/cmdline").read_bytes():
                    found.append(p)
            except OSError:
                pass
        return found

    [coordinator] = coordinators()
    os.kill(coordinator, signal.SIGKILL)
    proc.wait_for_output("resuming it from", 60)
    wait_until(lambda: any(p != coordinator for p in coordinators()), 30, "the resumed coordinator")
    children += coordinators()
    os.kill(proc.pid, signal.SIGTERM)
    proc.wait(60)
    assert proc.returncode == 130 and "Traceback" not in proc.stderr, proc.stderr
    wait_until(lambda: not any(pid_alive(p) for p in children), 15, "children to be gone")
    # What was recorded up to the stop is still readable.
    from logs.reader import read_recording

    rec = read_recording(tmp_path / "D" / "run.mcap")
    assert sum(1 for m in rec.messages if m.kind == "targets") > 0


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_children_do_not_outlive_a_terminated_or_killed_launcher(cli, tmp_path, sig):
    proc = cli.start("run", "convex", "--iterations", "100000", "--out", str(tmp_path / "D"))
    proc.wait_for_output("step 1/", 120)
    children = [int(p) for p in subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()]
    assert len(children) == 6
    os.kill(proc.pid, sig)  # only the launcher: its children are in sessions of their own
    proc.wait(60)
    wait_until(lambda: not any(pid_alive(p) for p in children), 15, "children to be gone")
    if sig == signal.SIGTERM:  # it had the time to say what was recorded, and why it stopped
        summary = json.loads((tmp_path / "D" / "summary.json").read_text())
        assert summary["aborted"] == "interrupted by SIGTERM"
        assert len(summary["J"]) >= 1 and summary["recording_complete"]
        assert "interrupted; what was recorded is in" in proc.stderr


def test_children_die_with_a_killed_launcher_that_ignores_sigint(tmp_path):
    # `swarm run &` from a non-interactive shell: SIGINT is inherited as ignored, so
    # interrupting the children with it cannot be how they learn the launcher is gone.
    import sys

    cmd = f"trap '' INT; exec {sys.executable} -m swarm run convex --iterations 100000 --out {tmp_path / 'D'}"
    proc = subprocess.Popen(["sh", "-c", cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    children: list[int] = []
    try:
        wait_until(lambda: len(swarm_children_of(proc.pid)) == 6, 120, "six children")
        children = swarm_children_of(proc.pid)
        wait_until(lambda: (tmp_path / "D" / "run.mcap").exists(), 120, "the recorder's file")
        time.sleep(3.0)  # every child past its start-up
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
        wait_until(lambda: not any(pid_alive(p) for p in children), 15, "children to be gone")
    finally:
        for p in [proc.pid, *children]:
            if pid_alive(p):
                os.kill(p, signal.SIGKILL)
        proc.communicate(timeout=30)


def test_run_says_its_run_id_hub_and_output_first_and_takes_a_run_id(cli, tmp_path):
    out = tmp_path / "D"
    res = cli.run("run", "convex", "--iterations", "3", "--run-id", "lab-7", "--out", str(out), timeout=180)
    assert res.returncode == 0, res.stderr
    first = res.stderr.splitlines()[0]
    assert "run id lab-7" in first and "hub tls/127.0.0.1:" in first and f"output {out}" in first, res.stderr
    from logs.reader import read_recording

    topics = read_recording(out / "run.mcap").topics()
    assert topics and all(t.startswith("swarm/lab-7/") for t in topics), sorted(topics)[:3]
    quiet = cli.run("run", "convex", "--iterations", "3", "--out", str(tmp_path / "Q"), "--quiet", timeout=180)
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    assert quiet.stdout.strip() == f"wrote {tmp_path / 'Q' / 'run.mcap'} and {tmp_path / 'Q' / 'summary.json'}"


def test_a_full_mesh_of_peers_reproduces_sim_too(cli, tmp_path):
    out = tmp_path / "mesh"
    res = cli.run("run", "obstacles3", "--iterations", "60", "--seed", "3", "--topology", "mesh", "--out", str(out), "--quiet", timeout=240)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["J"] == simulate(load_scenario("obstacles3").replace(iterations=60, seed=3)).J
    # The recorder's command line is in the file: peers here, clients of the hub by default.
    from logs.reader import read_recording

    command = json.loads(read_recording(out / "run.mcap").metadata["run"]["command"])
    assert "--mode" not in command


def test_by_default_every_child_is_a_client_of_the_hub(convex150):
    from logs.reader import read_recording

    _, out = convex150
    command = json.loads(read_recording(out / "run.mcap").metadata["run"]["command"])
    assert command[command.index("--mode") + 1] == "client" and "--listen" not in command


def test_the_team_is_forked_by_the_spawner_yet_each_robot_is_the_launchers_own_child(cli, tmp_path):
    """swarm.app.spawner: robots are forked from one interpreter, then adopted by the launcher."""
    proc = cli.start("run", "convex", "--iterations", "100000", "--insecure", "--out", str(tmp_path / "D"))
    proc.wait_for_output("step 1/", 120)
    children = swarm_children_of(proc.pid)
    assert len(children) == 6  # recorder, coordinator, 4 robots; the spawner is gone once they started
    names = {}
    for pid in children:
        names[pid] = Path(f"/proc/{pid}/comm").read_text().strip()
        assert os.getsid(pid) == pid  # each in a session of its own, as a fresh interpreter would be
    robots = sorted(n for n in names.values() if n.startswith("robot "))
    assert robots == ["robot r1", "robot r2", "robot r3", "robot r4"]
    victim = next(pid for pid, n in names.items() if n == "robot r3")
    os.kill(victim, signal.SIGKILL)
    # The launcher waits for its adopted child like any other and says how it ended.
    proc.wait_for_output(f"robot r3 (pid {victim}) was killed by SIGKILL", 60)
    os.kill(proc.pid, signal.SIGTERM)
    proc.wait(60)
    assert proc.returncode == 130 and "Traceback" not in proc.stderr, proc.stderr
    wait_until(lambda: not any(pid_alive(p) for p in children), 15, "children to be gone")
    assert "swarm robot: interrupted" in (tmp_path / "D" / "logs" / "robot-r1.log").read_text()  # each forked robot writes its own log
