"""The viewer's model, live loop and playback over the in-memory bus; the layout file."""

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from logs import foxglove as fx
from logs.reader import Recorded, Recording
from logs.report import colour as report_colour
from logs.view import LiveView, MemorySink, Playback, ViewModel, ViewTeam
from swarm.domain.scenario import load_scenario
from transport import keys
from transport.bus import MemoryBus
from transport.messages import Event, RobotState, Targets

RUN = "v"
ROOT = Path(__file__).resolve().parents[2]


def _square(x, y, h=1.0):
    return np.array([[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]])


def _step(k, ids=("r1", "r2", "r3"), *, J=None):
    """The samples of one step: each robot's state, then the targets."""
    out = []
    for i, rid in enumerate(ids):
        x, y = 2.0 + 2 * i + 0.1 * k, 2.0
        out.append((keys.robot_state(RUN, rid), RobotState(rid, k, (x, y), _square(x, y), t_ns=1000 + k).to_msgpack()))
    targets = np.array([[2.0 + 2 * i + 0.1 * (k + 1), 2.0] for i in range(len(ids))])
    out.append((keys.targets(RUN), Targets(k, tuple(ids), targets, J if J is not None else 0.1 * k, t_ns=2000 + k).to_msgpack()))
    return out


def _feed(model, samples, t=0):
    outs = []
    for key, payload in samples:
        outs += model.feed(key, payload, t)
    return outs


def _team():
    return ViewTeam.of(load_scenario("obstacles5"), source="obstacles5")


def test_a_robot_has_the_report_colour_its_range_and_an_arrow_to_its_target():
    model = ViewModel(ViewTeam(ids=("r1", "r2", "r3"), ranges={"r1": 3.0, "r2": 4.0, "r3": 5.0}))
    outs = _feed(model, _step(0))
    assert [(t, m["step"], m["robots"]) for t, m, _ in outs] == [("/coverage", 0, 3)]
    topic, scene, _ = model.scene(5)
    ents = {e["id"]: e for e in scene["entities"]}
    assert topic == "/scene" and "map" not in ents and "coverage" in ents
    for i, rid in enumerate(("r1", "r2", "r3")):
        e = ents[f"robot/{rid}"]
        rgb = e["spheres"][0]["color"]
        assert (rgb["r"], rgb["g"], rgb["b"]) == pytest.approx(report_colour(i)[:3], abs=1e-3)  # as in swarm report's figure
        assert e["texts"][0]["text"] == f"{rid} ({3 + i} m)"
        circle = np.array([[p["x"], p["y"]] for p in e["lines"][1]["points"]])
        assert np.hypot(*(circle - [2.0 + 2 * i, 2.0]).T) == pytest.approx(3 + i, abs=1e-3)
        assert len(e["arrows"]) == 1 and e["arrows"][0]["shaft_length"] + e["arrows"][0]["head_length"] == pytest.approx(0.1)


def test_a_lost_robot_is_deleted_from_the_scene_and_comes_back_when_it_joins():
    model = ViewModel()
    _feed(model, _step(0))
    model.scene(0)
    lost = Event(kind="lost", source="coordinator", robot_id="r2", step=1, detail="liveliness token gone")
    outs = model.feed(keys.event(RUN, "coordinator"), lost.to_msgpack(), 7)
    assert outs == [("/events", fx.log_line("lost robot r2 at step 1: liveliness token gone", "coordinator", 7, level=3), 7)]
    _, scene, _ = model.scene(8)
    assert [d["id"] for d in scene["deletions"]] == ["robot/r2"] and "robot/r2" not in {e["id"] for e in scene["entities"]}
    model.feed(keys.event(RUN, "coordinator"), Event(kind="joined", source="coordinator", robot_id="r2", step=3).to_msgpack(), 9)
    _feed(model, _step(3))
    _, scene, _ = model.scene(10)
    assert scene["deletions"] == [] and "robot/r2" in {e["id"] for e in scene["entities"]}


def test_garbage_and_messages_on_a_key_they_may_not_use_are_dropped_and_counted():
    model = ViewModel()
    assert model.feed(keys.robot_state(RUN, "r1"), b"\x00garbage", 0) == []
    forged = RobotState("r2", 0, (1.0, 1.0), _square(1, 1), t_ns=1).to_msgpack()
    assert model.feed(keys.robot_state(RUN, "r1"), forged, 0) == []
    ev = Event(kind="done", source="coordinator").to_msgpack()
    assert model.feed(keys.event(RUN, "r1"), ev, 0) == [] and not model.done  # a robot cannot end the run in the view
    assert model.dropped["spoofed_key"] == 2 and sum(v for k, v in model.dropped.items() if k.startswith("malformed:")) == 1
    assert model.states == {}


def test_the_map_is_drawn_only_when_the_viewer_is_given_the_scenario():
    with_map = ViewModel(_team())
    assert "from obstacles5" in with_map.intro(0)[0][1]["message"]
    ents = {e["id"]: e for e in with_map.scene(0)[1]["entities"]}
    assert len(ents["map"]["lines"]) == 1 + len(load_scenario("obstacles5").obstacles) and ents["map"]["triangles"]
    blind = ViewModel()
    assert "not known to this viewer" in blind.intro(0)[0][1]["message"]
    assert "map" not in {e["id"] for e in blind.scene(0)[1]["entities"]}


def test_the_explored_region_grows_and_is_sent_again_only_when_asked():
    model = ViewModel()
    _feed(model, _step(0))
    first = model.explored(0)
    assert first is not None and model.explored(1) is None
    again = model.explored(2, again=True)
    assert again is not None and again[1]["entities"][0]["triangles"] == first[1]["entities"][0]["triangles"]
    _feed(model, _step(10))  # robots moved 1 m right
    assert model._seen.area > 0
    area_before = model._seen.area
    model.explored(3)
    assert model._seen.area > area_before


def _publish(bus, samples):
    for key, payload in samples:
        bus.publish(key, payload)


def test_live_view_serves_every_step_and_stops_after_the_run_when_asked():
    hub = MemoryBus()
    sink = MemorySink()
    view = LiveView(hub.peer(), sink, run=RUN, until_done=True, max_hz=1000.0)
    t = threading.Thread(target=view.run)
    t.start()
    pub = hub.peer()
    for k in range(20):
        _publish(pub, _step(k))
    pub.publish(keys.event(RUN, "coordinator"), Event(kind="done", source="coordinator", step=19).to_msgpack())
    t.join(10)
    assert not t.is_alive()
    steps = [m["step"] for topic, m, _ in sink.messages if topic == "/coverage"]
    assert steps == list(range(20))
    scenes = [m for topic, m, _ in sink.messages if topic == "/scene"]
    assert 1 <= len(scenes) <= 20 and view.scenes == len(scenes)
    assert any(topic == "/explored" for topic, _, _ in sink.messages)
    assert [m for topic, m, _ in sink.messages if topic == "/events"][-1]["message"] == "done at step 19"


def test_a_viewer_that_falls_behind_drops_the_oldest_samples_and_never_blocks_the_publisher():
    hub = MemoryBus()
    view = LiveView(hub.peer(), MemorySink(), run=RUN, queue_size=10)
    view.bus.subscribe(keys.run_space(RUN), view._push)  # subscribed, but its loop is not running: it is stalled
    pub = hub.peer()
    for k in range(10):
        _publish(pub, _step(k))  # 4 samples per step: returns at once every time
    assert len(view.queue) == 10 and view.overflow == 30
    assert [RobotState.from_msgpack(p).step for key, p, _ in view.queue if "state" in key][0] == 7  # the newest kept


def _recording(steps):
    msgs, t = [], 0
    for k in range(steps):
        for key, payload in _step(k):
            t += 1_000_000
            kind = "targets" if key.endswith("targets") else "robot_state"
            msgs.append(Recorded(topic=key, kind=kind, log_time=t, publish_time=t, sequence=len(msgs), data=payload))
    return Recording(path=Path("mem.mcap"), messages=msgs)


def test_playback_from_a_step_sends_every_later_step_in_order():
    pb = Playback(_recording(30), rate=0)
    pb.seek(pb.time_of_step(12))
    sink = MemorySink()
    stop = threading.Event()
    pb.play(sink, stop=stop, idle=stop.set)
    steps = [m["step"] for topic, m, _ in sink.messages if topic == "/coverage"]
    assert steps == list(range(12, 30))
    scenes = [m for topic, m, _ in sink.messages if topic == "/scene"]
    first = {e["id"]: e for e in scenes[0]["entities"]}
    assert scenes and first["robot/r1"]["spheres"][0]["pose"]["position"]["x"] == pytest.approx(2.0 + 1.2)  # drawn at step 12 at once
    with pytest.raises(Exception, match="steps 0-29"):
        pb.time_of_step(30)


def test_the_layout_file_is_the_one_the_code_describes_and_every_panel_shows_a_served_topic():
    text = (ROOT / "docs" / "foxglove-layout.json").read_text()
    assert text == fx.layout_json(), "docs/foxglove-layout.json is stale: regenerate it with python -c 'from logs.foxglove import layout_json; print(layout_json(), end=\"\")'"
    layout = json.loads(text)

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    panels = layout["configById"]
    assert sorted(leaves(layout["layout"])) == sorted(panels)
    assert {p.split("!")[0] for p in panels} == {"3D", "Plot", "RosOut"}
    assert set(panels["3D!swarm"]["topics"]) <= set(fx.TOPICS) and panels["3D!swarm"]["followTf"] == fx.FRAME
    assert panels["Plot!coverage"]["paths"][0]["value"] == "/coverage.value" and panels["RosOut!events"]["topicToRender"] == "/events"


def test_a_viewer_address_that_is_taken_or_malformed_is_refused_before_anything_starts(tmp_path, capsys):
    import socket

    from swarm.app.cli import main

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["run", "convex", "--view", f"127.0.0.1:{port}", "--out", str(tmp_path / "a")]) == 2
        assert f"--view 127.0.0.1:{port}: cannot listen there" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
    for argv in (["run", "convex", "--view", "localhost"], ["view", "--serve", "127.0.0.1:99999"], ["replay", "x.mcap", "--view", ":80"]):
        assert main(argv) == 2
        assert "expected HOST:PORT" in capsys.readouterr().err
