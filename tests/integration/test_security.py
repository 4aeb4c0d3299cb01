"""``--secure``: mutual TLS keeps strangers out, access control keeps robots in their own keys.

Each test builds a secure mesh on a free loopback port: a hub with the
launcher's certificate and a subscriber with the recorder's (or the
coordinator's), as ``swarm run`` would, then tries to get in or to forge.
"""

import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from swarm.app.certs import generate
from swarm.app.launcher import free_port
from swarm.domain.scenario import load_scenario
from swarm.app.sim import simulate
from transport import keys
from transport.security import SecureConfig
from transport.zenoh_bus import ZenohBus, ZenohOptions

from _procs import wait_until

pytestmark = pytest.mark.integration

RUN = "sec"
TEAM = ["r1", "r2", "r3", "r4"]  # the convex scenario's


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("certs")
    generate(d, TEAM)
    return d


@pytest.fixture(scope="module")
def foreign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same identities, issued by another CA."""
    d = tmp_path_factory.mktemp("foreign")
    generate(d, TEAM)
    return d


def secure_options(d: Path, name: str, *, listen: str = "tls/127.0.0.1:0", connect: tuple[str, ...] = ()) -> ZenohOptions:
    return ZenohOptions(listen=[listen], connect=list(connect), secure=SecureConfig.load(d, name, RUN))


class Mesh:
    """A hub (launcher certificate) and a recorder that keeps what it receives."""

    def __init__(self, certs: Path) -> None:
        self.certs = certs
        self.hub_endpoint = f"tls/127.0.0.1:{free_port()}"
        self.buses: list[ZenohBus] = []
        self.hub = self.bus("launcher", listen=self.hub_endpoint, connect=())
        self.recorder = self.bus("recorder")
        self.received: list[tuple[str, bytes]] = []
        self.tokens: list[str] = []
        self.recorder.subscribe(keys.run_space(RUN), lambda k, p: self.received.append((k, p)))
        self.recorder.watch_tokens(keys.alive_all(RUN), lambda k, up: self.tokens.append(k) if up else None)

    def bus(self, name: str, *, certs: Path | None = None, listen: str = "tls/127.0.0.1:0", connect: tuple[str, ...] | None = None) -> ZenohBus:
        opts = secure_options(certs or self.certs, name, listen=listen, connect=(self.hub_endpoint,) if connect is None else connect)
        b = ZenohBus(opts)
        self.buses.append(b)
        return b

    def peers(self, bus: ZenohBus) -> set[str]:
        return {str(z) for z in bus.session.info.peers_zid()}

    def close(self) -> None:
        for b in reversed(self.buses):
            b.close()


@pytest.fixture
def mesh(certs: Path) -> Iterator[Mesh]:
    m = Mesh(certs)
    try:
        yield m
    finally:
        m.close()


def _plain_config(**settings: object) -> zenoh.Config:
    conf = zenoh.Config()
    for key, value in {"mode": "peer", "scouting/multicast/enabled": False, "listen/endpoints": [], **settings}.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def test_without_a_certificate_of_the_swarm_ca_nothing_gets_in(mesh: Mesh, certs: Path, foreign: Path, cli) -> None:
    hub = mesh.hub_endpoint
    port = hub.rsplit(":", 1)[1]
    coordinator = mesh.bus("coordinator")
    coordinator.declare_token(keys.alive(RUN, "coordinator"))
    wait_until(lambda: keys.alive(RUN, "coordinator") in mesh.tokens, 10, "the coordinator's token")
    members = mesh.peers(mesh.hub)

    # Real robot processes: each waits for the coordinator it can only see over an authenticated link.
    common = ["robot", "convex", "--id", "r1", "--run-id", RUN, "--wait-for", "coordinator"]
    give_up = ["--startup-timeout", "4"]
    intruders = {
        "plain tcp": cli.start(*common, *give_up, "--connect", f"tcp/127.0.0.1:{port}"),
        "tls, no certificate": cli.start(*common, *give_up, "--connect", hub),
        "other CA": cli.start(*common, *give_up, "--connect", hub, "--secure", str(foreign)),
    }
    # In process: trusts the swarm's CA (so it can check the hub) but has no certificate of its own.
    no_client_cert = zenoh.open(_plain_config(**{"connect/endpoints": [hub], "transport/link/tls": {"root_ca_certificate": str(certs / "ca.pem")}}))
    try:
        legit = cli.start(*common, "--startup-timeout", "60", "--connect", hub, "--secure", str(certs))
        from_r1 = {keys.event(RUN, "r1"), keys.robot_state(RUN, "r1")}
        wait_until(lambda: any(k in from_r1 for k, _ in mesh.received) or legit.poll() is not None, 60, "the legitimate r1 to be heard")
        assert legit.poll() is None, legit.stderr
        for label, proc in intruders.items():
            assert proc.wait(30) == 2, f"{label}: {proc.stderr}"
            assert "no coordinator seen" in proc.stderr, f"{label}: {proc.stderr}"
            assert "Traceback" not in proc.stderr
        no_client_cert.put(keys.robot_state(RUN, "r1"), b"intruder")
        assert not [str(z) for z in no_client_cert.info.peers_zid()]
    finally:
        no_client_cert.close()
    assert legit.poll() is None  # it waits for targets; the cli fixture reaps it
    assert not [p for k, p in mesh.received if p == b"intruder"]
    assert len(mesh.peers(mesh.hub) - members) == 1  # the legitimate robot, and none of the others


def test_a_robot_cannot_publish_as_another_robot_or_as_the_coordinator(mesh: Mesh, certs: Path) -> None:
    coordinator_view: list[tuple[str, bytes]] = []
    coordinator = mesh.bus("coordinator")
    coordinator.subscribe(keys.run_space(RUN), lambda k, p: coordinator_view.append((k, p)))
    # r1 holds a valid certificate but turns its own access control off: only the receivers' rules stand.
    conf = secure_options(certs, "r1", connect=(mesh.hub_endpoint,)).to_config()
    conf.insert_json5("access_control/enabled", "false")
    rogue = zenoh.open(conf)
    try:
        wait_until(lambda: len(mesh.peers(mesh.recorder)) >= 3 and len(mesh.peers(coordinator)) >= 3, 10, "the rogue robot to join the mesh")
        forged = {
            keys.robot_state(RUN, "r2"): b"forged r2 state",
            keys.targets(RUN): b"forged targets",
            keys.event(RUN, "coordinator"): b"forged coordinator event",
            keys.event(RUN, "r2"): b"forged r2 event",
        }
        for key, payload in forged.items():
            rogue.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        rogue.liveliness().declare_token(keys.alive(RUN, "robot", "r2"))
        rogue.liveliness().declare_token(keys.alive(RUN, "coordinator"))
        # Controls on the same links: r1's own keys, and the real coordinator's targets, do arrive.
        rogue.liveliness().declare_token(keys.alive(RUN, "robot", "r1"))
        rogue.put(keys.robot_state(RUN, "r1"), b"own state", congestion_control=zenoh.CongestionControl.BLOCK)
        coordinator.publish(keys.targets(RUN), b"real targets")
        wait_until(lambda: (keys.robot_state(RUN, "r1"), b"own state") in mesh.received, 10, "r1's own state at the recorder")
        wait_until(lambda: (keys.targets(RUN), b"real targets") in mesh.received, 10, "the real targets at the recorder")
        wait_until(lambda: (keys.robot_state(RUN, "r1"), b"own state") in coordinator_view, 10, "r1's own state at the coordinator")
        wait_until(lambda: keys.alive(RUN, "robot", "r1") in mesh.tokens, 10, "r1's own token")
        time.sleep(0.3)  # anything forged was sent before the controls, on the same links
    finally:
        rogue.close()
    for view in (mesh.received, coordinator_view):
        assert not [(k, p) for k, p in view if p in forged.values()]
    assert keys.alive(RUN, "robot", "r2") not in mesh.tokens
    assert keys.alive(RUN, "coordinator") not in mesh.tokens


@pytest.fixture(scope="module")
def secure_run(certs: Path, tmp_path_factory: pytest.TempPathFactory):
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("secure") / "D"
    proc = subprocess.run(
        [sys.executable, "-m", "swarm", "run", "convex", "--iterations", "40", "--seed", "1", "--secure", str(certs), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        start_new_session=True,
    )
    return proc, out


def test_a_secure_run_gives_the_same_J_as_sim(secure_run) -> None:
    proc, out = secure_run
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["J"] == simulate(load_scenario("convex").replace(iterations=40, seed=1)).J
    assert summary["messages"]["robot_state"] == 4 * 40 and summary["messages"]["targets"] == 40
    assert all(p["exit"] == 0 for p in summary["processes"])


def test_replay_and_record_through_a_secure_router(secure_run, certs: Path, cli, tmp_path: Path) -> None:
    _, out = secure_run
    router_ep = f"tls/127.0.0.1:{free_port()}"
    sec = ["--secure", str(certs), "--run-id", "copy"]
    router = cli.start("router", "--listen", router_ep, *sec)
    router.wait_for_output("zenoh router listening", 30)
    copy = tmp_path / "copy.mcap"
    recorder = cli.start("record", "convex", "--iterations", "40", "--seed", "1", "--out", str(copy), "--until-done", "4", "--connect", router_ep, *sec)
    replay = cli.run("replay", str(out / "run.mcap"), "--publish", "--rate", "0", "--connect", router_ep, "--wait-for", "recorder", *sec, timeout=60)
    assert replay.returncode == 0, replay.stderr
    assert recorder.wait(30) == 0, recorder.stderr
    from logs.reader import read_recording

    kinds = [m.kind for m in read_recording(copy).messages]
    assert kinds.count("robot_state") == 160 and kinds.count("targets") == 40


def _spoof(endpoint: str, run_id: str, steps: range, until) -> str:
    """Publish forged targets for every step, over and over until ``until()``, from a session without the run's certificates."""
    import numpy as np

    from transport.messages import Targets

    forged = [Targets(step=k, robot_ids=tuple(TEAM), targets=np.full((4, 2), 5.0), J=1.0).to_msgpack() for k in steps]
    try:
        with ZenohBus(ZenohOptions(connect=[endpoint])) as bus:
            while not until():
                for data in forged:
                    bus.publish(keys.targets(run_id), data)
                time.sleep(0.01)
        return "session opened"
    except Exception as exc:  # noqa: BLE001 - refused at the door is one of the outcomes
        return f"refused: {exc}"


@pytest.mark.parametrize("scheme", ["tcp", "tls"])
def test_a_default_run_keeps_out_a_process_without_its_certificates(cli, tmp_path, scheme):
    import re

    out = tmp_path / "D"
    iterations = 300
    proc = cli.start("run", "convex", "--iterations", str(iterations), "--seed", "1", "--step-timeout", "20", "--out", str(out))
    proc.wait_for_output("step 1/", 120)
    hub = re.search(r"hub (tls/127\.0\.0\.1:(\d+))", proc.stderr)
    run_id = re.search(r"run id (\S+)", proc.stderr)
    assert hub and run_id and "mutual TLS, certificates made for this run" in proc.stderr, proc.stderr
    assert (out / "certs" / "ca.key").stat().st_mode & 0o077 == 0  # the run's CA key is owner-only
    outcome = _spoof(f"{scheme}/127.0.0.1:{hub.group(2)}", run_id.group(1), range(0, iterations + 50), until=lambda: proc.poll() is not None)
    assert proc.wait(300) == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    # Whatever the stranger managed (a session to nowhere, or a refusal), the run is the undisturbed one.
    assert summary["J"] == simulate(load_scenario("convex").replace(iterations=iterations, seed=1)).J, outcome
    assert summary.get("dropped", {}).get("spoofed_targets", 0) == 0


def test_insecure_says_what_it_means(cli, tmp_path):
    res = cli.run("run", "convex", "--iterations", "3", "--insecure", "--out", str(tmp_path / "D"), timeout=180)
    assert res.returncode == 0, res.stderr
    assert "hub tcp/127.0.0.1:" in res.stderr and "IN THE CLEAR (--insecure)" in res.stderr
    assert not (tmp_path / "D" / "certs").exists()
