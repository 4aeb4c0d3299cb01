"""A process waiting for its peers says so, and what it still waits for."""

from __future__ import annotations

import pytest

from swarm.domain.errors import SwarmError
from transport import keys
from transport.bus import MemoryBus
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
