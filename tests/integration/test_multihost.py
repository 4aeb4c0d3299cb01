"""A swarm across hosts: Linux network namespaces on one bridge, talking through routers.

    router   10.231.0.1   swarm router --listen tls/10.231.0.1:7447
    a        10.231.0.2   robots r1, r2
    b        10.231.0.3   robots r3, r4
    control  10.231.0.4   coordinator and recorder
    site2    10.231.0.5   a second router, chained to the first

In the first two tests every process is a Zenoh peer that connects to the router
(and listens on its own host's address, so the peers also link to each other
directly), over mutual TLS with one certificate per process naming the addresses,
as the README's "Across machines" recipe does. In the third, two sites: the robots
are clients of the first router and the coordinator and recorder clients of the
second, which connects to the first, so every message crosses both routers. In
the fourth, a distributed team (robots as clients of a router on the site2 host)
is cut in two. Only addresses inside the namespaces made here are used.
"""

import json
import re
import time
from pathlib import Path

import pytest
from _netns import Hosts, available

from logs.reader import read_recording
from logs.replay import parse_run
from swarm.app.launcher import summary_from_recording
from swarm.domain.scenario import load_scenario

pytestmark = pytest.mark.skipif(available() is not None, reason=str(available()))

ROBOTS = {"a": ["r1", "r2"], "b": ["r3", "r4"]}
LEASE = ["--lease-ms", "1500"]  # a host cut off for 2 s is declared gone within it; 1 s once dropped a robot of the other host under load


@pytest.fixture(scope="module")
def hosts():
    h = Hosts(["router", "a", "b", "control", "site2"])
    try:
        yield h
    finally:
        h.close()


@pytest.fixture(scope="module")
def certs(hosts, tmp_path_factory):
    from swarm.app.certs import generate

    d = tmp_path_factory.mktemp("certs")
    generate(d, [r for ids in ROBOTS.values() for r in ids], hosts=list(hosts.addr.values()))
    return ["--secure", str(d)]


def _router(hosts):
    return f"tls/{hosts.addr['router']}:7447"


def _swarm(cli, hosts, certs, run_id, iterations, out, *, control_router=None):
    """Recorder, coordinator and robots, each on its host.

    control_router: None, every process a peer linked through the router (and
    directly); else the endpoint of the router the control host's processes are
    clients of, the robots being clients of the first router.
    """
    common = ["convex", "--run-id", run_id, "--iterations", str(iterations), "--seed", "1", *LEASE, *certs]

    def on(host):
        if control_router is None:
            return ["--connect", _router(hosts), "--listen", f"tls/{hosts.addr[host]}:0"]
        return ["--connect", control_router if host == "control" else _router(hosts), "--mode", "client"]

    recorder = cli.start("record", *common, *on("control"), "--out", str(out), "--until-done", "4", prefix=hosts.prefix("control"))
    coordinator = cli.start("coordinator", *common, *on("control"), "--wait-for", "recorder", prefix=hosts.prefix("control"))
    robots = [
        cli.start("robot", *common, *on(host), "--id", rid, "--wait-for", "coordinator,recorder", prefix=hosts.prefix(host)) for host, ids in ROBOTS.items() for rid in ids
    ]
    return recorder, coordinator, robots


@pytest.fixture(scope="module")
def router(hosts, certs):
    from conftest import Cli

    c = Cli()
    # Its run id is the one its access rules are for: one router per run here.
    proc = c.start("router", "--listen", _router(hosts), *LEASE, *certs, "--run-id", "hosts", prefix=hosts.prefix("router"))
    proc.wait_for_output("zenoh router listening", 30)
    try:
        yield proc
    finally:
        c.reap()


def _sim_J(cli, tmp_path, iterations):
    res = cli.run("sim", "convex", "--iterations", str(iterations), "--seed", "1", "--out", str(tmp_path / "sim"), "--quiet")
    assert res.returncode == 0, res.stderr
    return json.loads((tmp_path / "sim" / "summary.json").read_text())["J"]


def test_a_swarm_across_three_hosts_and_a_router_equals_swarm_sim(cli, hosts, certs, router, tmp_path):
    out = tmp_path / "run.mcap"
    recorder, coordinator, robots = _swarm(cli, hosts, certs, "hosts", 120, out)
    for p in [coordinator, *robots, recorder]:
        assert p.wait(120) == 0, p.stderr + p.stdout
    J = summary_from_recording(out, load_scenario("convex").replace(iterations=120, seed=1))["J"]
    assert J == _sim_J(cli, tmp_path, 120)


ITERATIONS = 1500


def test_a_host_cut_off_for_two_seconds_loses_its_robots_which_rejoin(cli, hosts, certs, router, tmp_path):
    out = tmp_path / "run.mcap"
    # Long enough that the team of two cannot finish it during the cut: 300 steps
    # once took under 5 s, so the cut came after the run.
    recorder, coordinator, robots = _swarm(cli, hosts, certs, "hosts", ITERATIONS, out)
    coordinator.wait_for_output("coordinator: team of 4 ready", 60)
    hosts.link("a", up=False)
    time.sleep(2.0)
    hosts.link("a", up=True)
    for p in [coordinator, *robots, recorder]:
        assert p.wait(180) == 0, p.stderr + p.stdout
    log = parse_run(read_recording(out))
    assert log.steps == list(range(ITERATIONS))  # the run completed
    events = [(e.kind, e.robot_id, e.step) for e in log.events if e.source == "coordinator" and e.kind in ("lost", "joined", "stale")]
    for rid in ROBOTS["a"]:
        lost = [k for kind, r, k in events if r == rid and kind in ("lost", "stale")]
        joined = [k for kind, r, k in events if r == rid and kind == "joined"]
        assert lost and joined and joined[0] > lost[0], events  # lost when cut off, back after
        assert all(rid in log.targets[k].robot_ids for k in range(joined[0], ITERATIONS))  # and in the team to the end
    assert not [e for e in events if e[1] in ROBOTS["b"]], events  # host b was never cut off
    back = max(k for kind, r, k in events if kind == "joined")
    assert back < ITERATIONS - 100  # and rejoined well before the end


def test_two_sites_through_chained_routers_equal_swarm_sim(cli, hosts, certs, router, tmp_path):
    """The robots' site and the control site each have a router; the second connects to the first."""
    from conftest import Cli

    c = Cli()
    site2 = f"tls/{hosts.addr['site2']}:7447"
    try:
        second = c.start("router", "--listen", site2, "--connect", _router(hosts), *LEASE, *certs, "--run-id", "hosts", prefix=hosts.prefix("site2"))
        second.wait_for_output("zenoh router listening", 30)
        out = tmp_path / "run.mcap"
        recorder, coordinator, robots = _swarm(cli, hosts, certs, "hosts", 120, out, control_router=site2)
        for p in [coordinator, *robots, recorder]:
            assert p.wait(120) == 0, p.stderr + p.stdout
        J = summary_from_recording(out, load_scenario("convex").replace(iterations=120, seed=1))["J"]
        assert J == _sim_J(cli, tmp_path, 120)
        assert second.poll() is None  # the second router carried the run and is still up
    finally:
        c.reap()


PARTITION_CUT = 3.0
PARTITIONS = ["--zenoh-config", str(Path(__file__).resolve().parents[2] / "docs" / "zenoh-partitions.json5")]


def _decisions(path):
    """robot id -> [(receive time ns, step, decided at ns, robots whose states it used)], from the recording, in receive order."""
    from mcap.reader import make_reader

    from transport.messages import Decision

    out = {}
    with open(path, "rb") as f:
        for _, channel, m in make_reader(f).iter_messages():
            if channel.topic.endswith("/decision"):
                d = Decision.from_msgpack(m.data)
                out.setdefault(d.robot_id, []).append((m.log_time, d.step, d.t_ns, frozenset(r for r, _ in d.used)))
    return {rid: sorted(rows) for rid, rows in out.items()}


_SKIPPED = re.compile(r"skipped steps (\d+)-")


def _rejoined_at(rows, events, rid, healed):
    """The step robot rid had reached by itself when it heard the team again after ``healed``.

    rows: its recorded decisions (``_decisions``); events: the run's events. Its first decision made after the heal, or, if it found itself behind the
    team, the step it skipped from (its ``stale`` event), whichever is lower.
    Both come from the recording, which never has what it decided while cut
    off; a robot that stalled during the cut would rejoin at the step it was cut
    at. Receive times do not tell: decisions queued on the cut link reach the
    recorder only after the heal (seen: r1's steps 40-62, made in the first
    1.3 s of the cut, arrived 0.1 s after it).
    """
    steps = [k for _, k, made, _ in rows if made > healed]
    for e in events:
        if e.robot_id == rid and e.kind == "stale" and e.t_ns > healed:
            m = _SKIPPED.search(e.detail)
            assert m, e.detail
            steps.append(int(m.group(1)))
    return min(steps)


def test_a_distributed_team_cut_in_two_keeps_deciding_on_both_sides(cli, hosts, certs, tmp_path):
    """Distributed robots, clients of a router (as ``swarm run --distributed``); host a cut off for 3 s.

    The connected side (r3, r4, the monitor and the recorder) waits for r1 and r2
    at most its age bound, then goes on; the router closes the dead links within
    the second docs/zenoh-partitions.json5 allows (by default it would block the
    others' messages for 5 s). Cut off, r1 and r2 keep deciding on their own and,
    healed, are heard again and skip to the team's step.
    """
    from conftest import Cli

    c = Cli()
    router = f"tls/{hosts.addr['site2']}:7447"
    try:
        hub = c.start("router", "--listen", router, *LEASE, *certs, *PARTITIONS, "--run-id", "split", prefix=hosts.prefix("site2"))
        hub.wait_for_output("zenoh router listening", 30)
        common = ["convex", "--run-id", "split", "--iterations", str(ITERATIONS), "--seed", "1", *LEASE, *certs, *PARTITIONS]
        on = ["--connect", router, "--mode", "client"]
        out = tmp_path / "run.mcap"
        recorder = c.start("record", *common, *on, "--out", str(out), "--until-done", "4", prefix=hosts.prefix("control"))
        monitor = c.start("coordinator", *common, *on, "--monitor", "--wait-for", "recorder", prefix=hosts.prefix("control"))
        robots = [
            c.start("robot", *common, *on, "--id", rid, "--distributed", "--wait-for", "coordinator,recorder", prefix=hosts.prefix(host))
            for host, ids in ROBOTS.items()
            for rid in ids
        ]
        monitor.wait_for_output("the team is stepping", 60)
        time.sleep(0.5)
        cut = time.time_ns()
        hosts.link("a", up=False)
        time.sleep(PARTITION_CUT)
        hosts.link("a", up=True)
        healed = time.time_ns()
        for p in [*robots, monitor, recorder]:
            assert p.wait(240) == 0, p.stderr + p.stdout
    finally:
        c.reap()
    decisions = _decisions(out)
    events = parse_run(read_recording(out)).events
    for rid in ROBOTS["b"]:  # never cut off: decided all along, with short waits
        rows = decisions[rid]
        during = [t for t, _, _, _ in rows if cut <= t <= healed]
        assert len(during) >= 20, (rid, len(during))
        times = [cut, *during, healed]
        gaps = [b - a for a, b in zip(times, times[1:])]
        assert max(gaps) < 2.5e9, (rid, max(gaps) / 1e9)  # age bound 1 s + a dead link closed within 1 s
        assert rows[-1][1] >= ITERATIONS - 2  # to the end (the last step has nothing left to decide)
    for rid in ROBOTS["a"]:
        rows = decisions[rid]
        before = max(k for _, k, made, _ in rows if made < cut)
        assert _rejoined_at(rows, events, rid, healed) >= before + 20, rid  # it went on deciding while cut off
        assert [k for t, k, _, _ in rows if t > healed], f"{rid} was not heard again"
        assert rows[-1][1] >= ITERATIONS - 50  # and was heard to the end of the run
    print("waiting:", [(e.source, e.detail) for e in events if e.kind == "waiting"])  # shown with -s: who listened again, and how
    team = {r for ids in ROBOTS.values() for r in ids}
    for rid, rows in decisions.items():  # healed, everyone decides from everyone again (r2 once went on alone)
        late = [used == team - {rid} for t, _, _, used in rows if healed + 3e9 < t < healed + 8e9]
        assert len(late) >= 50, (rid, len(late))
        assert sum(late) >= 0.8 * len(late), (rid, sum(late), len(late), [e.detail for e in events if e.source == rid and e.kind == "waiting"])
