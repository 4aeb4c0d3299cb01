"""A hostile bus: bad messages published into a live run are dropped, counted, recorded, and harmless."""

import math

import msgpack
import numpy as np
import pytest

from logs.reader import read_recording
from swarm.domain.scenario import load_scenario
from swarm.app.sim import simulate
from transport import keys
from transport.messages import RobotState, Targets
from transport.presence import wait_for_roles
from transport.zenoh_bus import ZenohBus, ZenohOptions

pytestmark = pytest.mark.integration


def _state(robot_id, step, **over):
    d = {"v": 1, "type": "robot_state", "robot_id": robot_id, "step": step, "pose": [1.0, 1.0], "polygon": [0.0, 0.0, 2.0, 0.0, 2.0, 2.0], "t_ns": 1}
    d.update(over)
    return msgpack.packb(d)


def test_hostile_messages_are_dropped_counted_recorded_and_do_not_corrupt_the_run(swarm_run):
    iterations = 120
    with swarm_run("convex", iterations=iterations, seed=1, step_timeout=20) as swarm:
        run = swarm.run_id
        swarm.wait_for_step(5)
        k = swarm.step
        hostile = {
            keys.robot_state(run, "r1"): [
                b"\x00\xffnot msgpack at all",
                _state("r1", k + 1, v=99),  # wrong schema version
                _state("r1", k + 1, pose=[math.nan, 1.0]),
                _state("r1", k + 1, pose=[math.inf, 1.0]),
                _state("r1", k + 1, pose=[1e300, 1.0]),  # huge coordinates
                _state("r1", k + 1, polygon=[0.5] * 2_000_000),  # a million vertices, 18 MB
                _state("r1", 0),  # a replayed old step
                _state("r2", k + 1),  # r2's state on r1's key
            ],
            keys.robot_state(run, "intruder"): [_state("intruder", k + 1)],  # not in the team
            keys.targets(run): [
                Targets(step=1, robot_ids=("r1", "r2", "r3", "r4"), targets=np.full((4, 2), 5.0), J=1.0).to_msgpack(),  # replayed/spoofed
            ],
        }
        with ZenohBus(ZenohOptions(connect=[swarm.hub])) as bus:
            wait_for_roles(bus, run, ["coordinator", "recorder"], 30.0, who="test")  # mesh links up
            for key, payloads in hostile.items():
                for payload in payloads:
                    bus.publish(key, payload)
            summary = swarm.wait()  # the session stays open: closed at once, it can drop what is still queued
    # The run was not corrupted: exactly the J sequence of an undisturbed run, and the
    # positions are each robot's own (r2's state on r1's key is not r2's pose).
    sim = simulate(load_scenario("convex").replace(iterations=iterations, seed=1))
    assert summary["J"] == sim.J
    np.testing.assert_allclose(summary["positions"], sim.positions, rtol=0, atol=1e-9)
    assert summary["malformed_recorded"].get("spoofed_key") == 1
    dropped = summary["dropped"]
    assert dropped.get("malformed:garbage") == 1
    assert dropped.get("malformed:schema_version") == 1
    assert dropped.get("malformed:non_finite") == 2
    assert dropped.get("malformed:out_of_range") == 1
    assert dropped.get("malformed:too_large") == 1
    assert dropped.get("late") == 1
    assert dropped.get("spoofed_key") == 1
    assert dropped.get("unknown_robot") == 1
    assert dropped.get("spoofed_targets") == 1
    # Every hostile message is in the recording, bytes intact, on the channel it came in on.
    rec = read_recording(swarm.mcap_path)
    recorded = {}
    for m in rec.messages:
        recorded.setdefault(m.topic, []).append(m.data)
    for key, payloads in hostile.items():
        for payload in payloads:
            assert payload in recorded[key], key
    assert all(p["exit"] == 0 for p in summary["processes"])


def test_forged_sources_list_typed_types_and_negative_clocks_do_not_end_the_run(swarm_run):
    # From the outside, on keys a robot may use: a coordinator "error", "done" and "lost" on r1's
    # event key, a message whose type is a list, and a valid state with t_ns = -1.
    from transport.messages import Event

    iterations = 120
    with swarm_run("convex", iterations=iterations, seed=1, step_timeout=20) as swarm:
        run = swarm.run_id
        swarm.wait_for_step(5)
        with ZenohBus(ZenohOptions(connect=[swarm.hub])) as bus:
            wait_for_roles(bus, run, ["coordinator", "recorder"], 30.0, who="test")
            for kind in ("error", "done", "lost"):
                forged = Event(kind=kind, source="coordinator", robot_id="r2", step=swarm.step + 1, detail="forged")
                bus.publish(keys.event(run, "r1"), forged.to_msgpack())
            bus.publish(keys.event(run, "r2"), msgpack.packb({"type": ["event"], "v": 1}))
            bus.publish(keys.robot_state(run, "r3"), msgpack.packb({"type": ["robot_state"]}))
            # Step 0 is long past: the coordinator drops it as late, the recorder must still write it.
            # (A well-formed state for the next step on r4's key would be r4's, in the clear: see --secure.)
            bus.publish(keys.robot_state(run, "r4"), _state("r4", 0, t_ns=-1))
            summary = swarm.wait()  # the session stays open: closed at once, it can drop what is still queued
    assert summary["J"] == simulate(load_scenario("convex").replace(iterations=iterations, seed=1)).J
    assert summary["faults"] == [] and summary["malformed_recorded"].get("spoofed_key") == 3  # the forged coordinator events
    rec = read_recording(swarm.mcap_path)  # whole, and with every message the attacker sent
    assert rec.complete
    assert sum(1 for m in rec.messages if m.topic.endswith("/event/r1") and b"forged" in m.data) == 3
    assert any(m.topic.endswith("/robot/r4/state") and m.publish_time == m.log_time and b"\xff" in m.data for m in rec.messages)  # t_ns = -1, kept


def test_a_flood_of_far_future_states_is_dropped_counted_and_not_buffered(swarm_run):
    # Well-formed states on r1's own key, each at the vertex limit (about 360 KB), for steps
    # beyond the run's end: the coordinator used to buffer every one of them for good.
    from coordinator.node import STEPS_AHEAD
    from transport.messages import MAX_POLYGON_VERTICES

    iterations, flood = 200, 150  # the run outlasts the flood by far: every state reaches the coordinator before its end
    ring = np.linspace(0.0, 2 * np.pi, MAX_POLYGON_VERTICES, endpoint=False)
    polygon = np.stack([5.0 + 4.0 * np.cos(ring), 5.0 + 4.0 * np.sin(ring)], axis=1).reshape(-1).tolist()
    with swarm_run("convex", iterations=iterations, seed=1, step_timeout=20) as swarm:
        run = swarm.run_id
        swarm.wait_for_step(5)
        with ZenohBus(ZenohOptions(connect=[swarm.hub])) as bus:
            wait_for_roles(bus, run, ["coordinator", "recorder"], 30.0, who="test")
            for i in range(flood):
                bus.publish(keys.robot_state(run, "r1"), _state("r1", iterations + STEPS_AHEAD + i, polygon=polygon))
            summary = swarm.wait()  # the session stays open: closed at once, it can drop what is still queued
    assert summary["J"] == simulate(load_scenario("convex").replace(iterations=iterations, seed=1)).J
    assert summary["dropped"].get("too_far_ahead") == flood
    assert summary["messages"]["robot_state"] == 4 * iterations + flood  # every one recorded, nothing genuine lost
    assert all(p["exit"] == 0 for p in summary["processes"])
