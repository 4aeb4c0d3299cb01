"""A process waiting for its peers says so, and what it still waits for."""

from __future__ import annotations

import time

import pytest

from swarm.domain.errors import SwarmError
from transport import keys
from transport.bus import MemoryBus, Reopenable
from transport.presence import wait_for_roles


def test_waiting_for_a_missing_peer_is_never_silent() -> None:
    bus = MemoryBus()
    token = bus.declare_token(keys.alive("run1", "recorder"))
    lines: list[str] = []
    with pytest.raises(SwarmError, match="no coordinator seen on run 'run1' within 0.5 s"):
        wait_for_roles(bus, "run1", ["coordinator", "recorder"], 0.5, who="robot r4", say=lines.append, every=0.1)
    token.close()
    assert len(lines) >= 3, lines
    assert all(line.startswith("robot r4: waiting for coordinator on run 'run1' (1/2 seen, ") for line in lines), lines


def test_no_word_when_the_peers_are_there() -> None:
    bus = MemoryBus()
    tokens = [bus.declare_token(keys.alive("run1", role)) for role in ("coordinator", "recorder")]
    lines: list[str] = []
    wait_for_roles(bus, "run1", ["coordinator", "recorder"], 5.0, who="robot r1", say=lines.append, every=0.1)
    assert lines == []
    for t in tokens:
        t.close()


def test_the_coordinator_says_whom_it_waits_for() -> None:
    from coordinator.core import CoordinatorCore
    from coordinator.node import CoordinatorNode
    from swarm.domain.scenario import load_scenario

    bus = MemoryBus()
    lines: list[str] = []
    core = CoordinatorCore(load_scenario("convex").replace(algorithm="baseline").mission())
    node = CoordinatorNode(core, bus, run="run1", startup_timeout=0.5, say=lines.append, say_every=0.1)
    with pytest.raises(SwarmError, match="robots r1, r2, r3, r4 not ready within 0.5 s"):
        node.run()
    assert len(lines) >= 3, lines
    assert all(line.startswith("coordinator: waiting for r1, r2, r3, r4 (0/4 robots ready, ") for line in lines), lines


def test_a_recorder_hearing_nothing_of_its_run_says_so_once(tmp_path) -> None:
    import threading

    from logs.recorder import Recorder

    bus = MemoryBus()
    lines: list[str] = []
    rec = Recorder(bus, tmp_path / "r.mcap", run="wrong-id", say=lines.append, quiet_after=0.3)
    t = threading.Thread(target=rec.run, kwargs={"ready": True})
    t.start()
    try:
        deadline = time.monotonic() + 5.0
        while len(lines) < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)  # and not again
    finally:
        rec.stop()
        t.join(10)
    assert len(lines) == 1 and "nothing on swarm/wrong-id/** after 0.3 s: is --run-id 'wrong-id' right?" in lines[0], lines


def test_a_connect_to_nowhere_is_said_at_once(capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    from swarm.app.common import say_if_unlinked
    from transport.zenoh_bus import ZenohBus, ZenohOptions

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # free, and nothing will listen there
    with ZenohBus(ZenohOptions(connect=[f"tcp/127.0.0.1:{port}"])) as bus:
        say_if_unlinked(bus, [f"tcp/127.0.0.1:{port}"], "robot r1", wait=0.5)
    err = capsys.readouterr().err
    assert f"robot r1: no link to tcp/127.0.0.1:{port} after 0.5 s: nothing answers there" in err


def test_a_reopened_session_keeps_its_subscriptions_and_tokens_and_the_old_ones_go() -> None:
    """ZenohBus.reopen: a new session (a new Zenoh id), every open handle declared on it, the old session closed."""
    import socket
    from typing import Any

    from transport.zenoh_bus import ZenohBus, ZenohOptions

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    hub = ZenohBus(ZenohOptions(listen=[f"tcp/127.0.0.1:{port}"]))
    client = ZenohBus(ZenohOptions(mode="client", listen=[], connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        got: list[bytes] = []
        tokens: list[tuple[str, bool]] = []
        client.subscribe("t/data", lambda key, payload: got.append(payload))
        gone = client.subscribe("t/other", lambda key, payload: got.append(b"closed " + payload))
        client.declare_token("t/alive/c")
        hub.watch_tokens("t/alive/*", lambda key, up: tokens.append((key, up)))

        def wait(cond: Any, what: str) -> None:
            deadline = time.monotonic() + 10
            while not cond():
                assert time.monotonic() < deadline, what
                time.sleep(0.02)
                hub.publish("t/data", b"x")

        wait(lambda: got and tokens == [("t/alive/c", True)], "the first session heard and seen")
        gone.close()
        before = client.session.info.zid()
        assert client.reopen()
        assert client.session.info.zid() != before
        got.clear()
        wait(lambda: got, "the new session hears")
        hub.publish("t/other", b"y")
        time.sleep(0.3)
        now: list[tuple[str, bool]] = []
        hub.watch_tokens("t/alive/*", lambda key, up: now.append((key, up)))  # a new watcher: the tokens alive now
        wait(lambda: now == [("t/alive/c", True)], "the token declared again")
        assert not [p for p in got if p.startswith(b"closed")]  # a handle closed before stays closed
    finally:
        client.close()
        hub.close()


def test_reopen_keeps_the_session_when_it_has_no_link() -> None:
    import socket

    from transport.zenoh_bus import ZenohBus, ZenohOptions

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with ZenohBus(ZenohOptions(connect=[f"tcp/127.0.0.1:{port}"])) as bus:
        before = bus.session
        assert not bus.reopen()
        assert bus.session is before


def test_the_zenoh_bus_is_one_a_peer_agent_may_reopen_and_the_memory_bus_is_not() -> None:
    """PeerAgent._check_hearing opens a new session only on a Reopenable bus, else it subscribes again."""
    from transport.zenoh_bus import ZenohBus

    assert issubclass(ZenohBus, Reopenable)
    assert not issubclass(MemoryBus, Reopenable)
