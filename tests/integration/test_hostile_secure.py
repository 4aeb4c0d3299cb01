"""A hostile robot under ``--secure``: r1's own certificate is not a key to the run.

The attacker holds robot r1's valid certificate (and turns its own access
control off, so only the receivers' rules stand). Everything r1's keys may
carry is tried (the attacks of ``test_hostile.py``), then what they may not:
the targets key, another robot's state key, the coordinator's event key,
other identities' liveliness tokens. What r1's keys carry is dropped, counted
and recorded; what they may not carry never reaches anyone. A well-formed
state for r1's next step is r1's to send (a robot may lie about itself: see
the README's threat model), so it is not among the attacks.
"""

import json
import math
import threading
import time

import msgpack
import numpy as np
import pytest
import zenoh

from coordinator.node import STEPS_AHEAD
from logs.reader import read_recording
from swarm.app.certs import generate
from swarm.app.launcher import free_port
from swarm.app.sim import simulate
from swarm.domain.errors import ProtocolError
from swarm.domain.scenario import load_scenario
from transport import keys
from transport.messages import MAX_POLYGON_VERTICES, Event, RobotState, Targets, decode
from transport.security import SecureConfig
from transport.zenoh_bus import ZenohOptions

from _procs import wait_until

pytestmark = pytest.mark.integration

TEAM = ["r1", "r2", "r3", "r4"]  # the convex scenario's
ITERATIONS, FLOOD = 200, 150  # the run outlasts the flood by far: every message reaches the coordinator before its end


def _state(robot_id, step, **over):
    d = {"v": 1, "type": "robot_state", "robot_id": robot_id, "step": step, "pose": [1.0, 1.0], "polygon": [0.0, 0.0, 2.0, 0.0, 2.0, 2.0], "t_ns": 1}
    d.update(over)
    return msgpack.packb(d)


def _rogue_r1(cert_dir, run_id: str, hub: str) -> zenoh.Session:
    """A session presenting r1's certificate, its own (egress) access control off."""
    conf = ZenohOptions(listen=["tls/127.0.0.1:0"], connect=[hub], secure=SecureConfig.load(cert_dir, "r1", run_id)).to_config()
    conf.insert_json5("access_control/enabled", "false")
    return zenoh.open(conf)


def test_a_robot_with_its_own_certificate_cannot_end_corrupt_or_cut_a_secure_run(cli, tmp_path) -> None:
    certs, out, run = tmp_path / "certs", tmp_path / "D", "hostile"
    generate(certs, TEAM)
    port = free_port()
    hub = f"tls/127.0.0.1:{port}"
    proc = cli.start(
        "run", "convex", "--iterations", str(ITERATIONS), "--seed", "1", "--step-timeout", "20",
        "--secure", str(certs), "--out", str(out), "--run-id", run, "--port", str(port), "--quiet",
    )  # fmt: skip
    ring = np.linspace(0.0, 2 * np.pi, MAX_POLYGON_VERTICES, endpoint=False)
    big = np.stack([5.0 + 4.0 * np.cos(ring), 5.0 + 4.0 * np.sin(ring)], axis=1).reshape(-1).tolist()
    # Keys r1 may not use: refused by every receiver (each payload is marked, to look for it later).
    refused = {
        keys.targets(run): [Targets(step=k, robot_ids=tuple(TEAM), targets=np.full((4, 2), 5.0), J=1.0).to_msgpack() for k in range(1, 40)],
        keys.robot_state(run, "r2"): [_state("r2", k, pose=[9.25, 9.25]) for k in range(1, 40)],
        keys.event(run, "coordinator"): [Event(kind=kind, source="coordinator", step=7, detail="refused").to_msgpack() for kind in ("error", "done")],
        keys.event(run, "r2"): [Event(kind="done", source="r2", step=7, detail="refused").to_msgpack()],
        keys.robot_state(run, "intruder"): [_state("intruder", 8)],  # not in the team, and not r1's key
    }
    refused_tokens = [keys.alive(run, "coordinator"), keys.alive(run, "robot", "r2"), keys.alive(run, "robot", "intruder")]
    seen_steps: list[int] = []
    lock = threading.Lock()

    def on_targets(sample: zenoh.Sample) -> None:
        with lock:
            seen_steps.append(Targets.from_msgpack(bytes(sample.payload.to_bytes())).step)

    rogue = _rogue_r1(certs, run, hub)
    try:
        sub = rogue.declare_subscriber(keys.targets(run), on_targets)
        # Linked to the hub, a Zenoh router that every process of the run is a client of, and the run is under way.
        wait_until(lambda: len(list(rogue.info.routers_zid())) >= 1 or proc.poll() is not None, 120, "the rogue r1 to link to the hub")
        wait_until(lambda: (seen_steps and max(seen_steps) >= 5) or proc.poll() is not None, 120, "step 5")
        assert proc.poll() is None, proc.stderr
        with lock:
            k = max(seen_steps)

        def put(key: str, payload: bytes) -> None:
            rogue.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

        for key, payloads in refused.items():
            for payload in payloads:
                put(key, payload)
        tokens = [rogue.liveliness().declare_token(t) for t in refused_tokens]
        # On r1's own keys: allowed through, then dropped by content.
        allowed = {
            keys.robot_state(run, "r1"): [
                b"\x00\xffnot msgpack at all",
                _state("r1", k + 1, v=99),  # wrong schema version
                _state("r1", k + 1, pose=[math.nan, 1.0]),
                _state("r1", k + 1, pose=[math.inf, 1.0]),
                _state("r1", k + 1, pose=[1e300, 1.0]),  # huge coordinates
                _state("r1", k + 1, polygon=[0.5] * 2_000_000),  # a million vertices, 18 MB
                _state("r1", 0),  # a replayed old step
                _state("r2", k + 1),  # r2's state on r1's key
                msgpack.packb({"type": ["robot_state"], "v": 1}),  # a list as the type
                _state("r1", 0, t_ns=-1),  # a negative clock (on a step long past)
            ],
            keys.event(run, "r1"): [
                *(Event(kind=kind, source="coordinator", robot_id="r2", step=k + 1, detail="forged").to_msgpack() for kind in ("error", "done", "lost")),
                msgpack.packb({"type": ["event"], "v": 1}),
            ],
        }
        for key, payloads in allowed.items():
            for payload in payloads:
                put(key, payload)
        flood = [_state("r1", ITERATIONS + STEPS_AHEAD + i, polygon=big) for i in range(FLOOD)]  # about 360 KB each
        for payload in flood:
            put(keys.robot_state(run, "r1"), payload)
        time.sleep(0.5)  # anything refused went out before the last of the flood, on the same links
        for t in tokens:
            t.undeclare()
        sub.undeclare()
    finally:
        rogue.close()
    assert proc.wait(300) == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())

    # The undisturbed run, each robot's positions its own.
    sim = simulate(load_scenario("convex").replace(iterations=ITERATIONS, seed=1))
    assert summary["J"] == sim.J
    np.testing.assert_allclose(summary["positions"], sim.positions, rtol=0, atol=1e-9)
    assert all(p["exit"] == 0 for p in summary["processes"])
    # Every drop by reason, and nothing else: no spoofed targets, no duplicate (refused r2 states never arrived).
    assert summary["dropped"] == {
        "malformed:garbage": 1,
        "malformed:schema_version": 1,
        "malformed:non_finite": 2,
        "malformed:out_of_range": 1,
        "malformed:too_large": 1,
        "malformed:wrong_type": 2,  # the list-typed state and event
        "late": 2,
        "spoofed_key": 1,
        "too_far_ahead": FLOOD,
    }
    assert summary["faults"] == []  # the forged coordinator 'lost' on r1's key is not a fault
    assert summary["malformed_recorded"].get("spoofed_key") == 4  # r2's state on r1's key, 3 forged coordinator events

    # The recording is whole, holds every genuine message and every allowed attack, and none of the refused.
    rec = read_recording(out / "run.mcap")
    assert rec.complete and summary["recording_complete"]
    recorded: dict[str, list[bytes]] = {}
    for m in rec.messages:
        recorded.setdefault(m.topic, []).append(m.data)
    for key, payloads in allowed.items():
        for payload in payloads:
            assert payload in recorded[key], key
    assert sum(1 for p in recorded[keys.robot_state(run, "r1")] if p in flood) == FLOOD
    assert summary["messages"]["robot_state"] == 4 * ITERATIONS + len(allowed[keys.robot_state(run, "r1")]) + FLOOD
    everything = {p for ps in recorded.values() for p in ps}
    for key, payloads in refused.items():
        assert not [p for p in payloads if p in everything], key
    ups = {t: sum(1 for p in recorded.get(t, []) if msgpack.unpackb(p)["alive"]) for t in refused_tokens}
    assert ups == {keys.alive(run, "coordinator"): 1, keys.alive(run, "robot", "r2"): 1, keys.alive(run, "robot", "intruder"): 0}  # the genuine holders' only
    attacks = {p for ps in allowed.values() for p in ps} | set(flood)
    for rid in TEAM:
        steps = set()
        for p in recorded[keys.robot_state(run, rid)]:
            try:
                st = decode(p)
            except ProtocolError:
                continue  # an attack on r1's key
            if isinstance(st, RobotState) and st.robot_id == rid and p not in attacks:
                steps.add(st.step)
        assert steps == set(range(ITERATIONS)), rid
        events = [decode(p) for p in recorded[keys.event(run, rid)] if p not in allowed.get(keys.event(run, rid), [])]
        assert any(isinstance(e, Event) and e.kind == "done" and e.source == rid for e in events), rid
    assert any(decode(p).kind == "done" for p in recorded[keys.event(run, "coordinator")])
    assert len(recorded[keys.targets(run)]) == ITERATIONS
