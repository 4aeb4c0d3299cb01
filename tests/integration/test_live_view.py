"""The live view over real processes: a Foxglove WebSocket client watches `swarm run --view`.

The client is our own small one (``_foxglove.FoxgloveClient``, the protocol over
the ``websockets`` package); every message it receives must parse strictly into
Foxglove's published definitions, shipped in the foxglove-sdk package.
"""

import json

from _foxglove import FoxgloveClient, parse_official

from swarm.app.launcher import free_port

TOPICS = ["/scene", "/coverage", "/events", "/explored"]
STEPS = 80


def _sim_J(cli, tmp_path, scenario, steps, seed):
    out = tmp_path / "sim"
    res = cli.run("sim", scenario, "--iterations", str(steps), "--seed", str(seed), "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    return json.loads((out / "summary.json").read_text())["J"]


def _check_official(received, client):
    """Every message fits the schema its channel advertised, and Foxglove's own definition where it has one."""
    import jsonschema

    advertised = {t: json.loads(ch["schema"]) for t, ch in client.channels.items()}
    for schema in advertised.values():
        jsonschema.Draft202012Validator.check_schema(schema)
    validators = {t: jsonschema.Draft202012Validator(schema) for t, schema in advertised.items()}
    for topic, _, msg in received:
        validators[topic].validate(msg)
        if topic in ("/scene", "/explored"):
            parse_official(msg, "foxglove.SceneUpdate")
        elif topic == "/events":
            parse_official(msg, "foxglove.Log")


def test_a_foxglove_client_watches_a_live_run_which_the_view_does_not_change(cli, tmp_path):
    port = free_port()
    out = tmp_path / "run"
    run = cli.start("run", "convex", "--iterations", str(STEPS), "--seed", "1", "--out", str(out), "--view", f"127.0.0.1:{port}")
    client = FoxgloveClient(f"ws://127.0.0.1:{port}", timeout=60)
    stalled = FoxgloveClient(f"ws://127.0.0.1:{port}", timeout=10, read=False)  # subscribes, then never reads
    try:
        assert client.subprotocol == "foxglove.sdk.v1"
        client.subscribe(TOPICS)
        stalled.subscribe(TOPICS)
        got = client.collect(lambda topic, msg: topic == "/coverage" and msg["step"] == STEPS - 1, timeout=120)
    finally:
        client.close()
    assert run.wait(120) == 0, run.stderr
    stalled.close()
    assert "live view at ws://127.0.0.1:" in run.stderr

    schemas = {t: (client.channels[t]["schemaName"], client.channels[t]["schemaEncoding"], client.channels[t]["encoding"]) for t in TOPICS}
    assert schemas == {
        "/scene": ("foxglove.SceneUpdate", "jsonschema", "json"),
        "/explored": ("foxglove.SceneUpdate", "jsonschema", "json"),
        "/events": ("foxglove.Log", "jsonschema", "json"),
        "/coverage": ("swarm.Coverage", "jsonschema", "json"),
    }
    _check_official(got, client)
    by_topic = {t: [m for topic, _, m in got if topic == t] for t in TOPICS}
    steps = [m["step"] for m in by_topic["/coverage"]]
    assert steps == sorted(set(steps)) and steps[-1] == STEPS - 1 and len(steps) >= STEPS - 20, steps  # advancing, one per step once connected
    scenes = by_topic["/scene"]
    assert len(scenes) >= 2
    last = {e["id"]: e for e in scenes[-1]["entities"]}
    assert {"map", "coverage", "robot/r1", "robot/r2", "robot/r3", "robot/r4"} <= set(last)
    assert all(last[f"robot/r{i}"]["spheres"] and last[f"robot/r{i}"]["texts"][0]["text"].startswith(f"r{i} (") for i in range(1, 5))
    assert by_topic["/explored"] and any("map: from convex" in m["message"] for m in by_topic["/events"])

    # The run's J is the one swarm sim computes, and the J the viewer served is the run's.
    summary = json.loads((out / "summary.json").read_text())
    assert summary["J"] == _sim_J(cli, tmp_path, "convex", STEPS, 1)
    assert all(m["value"] == summary["J"][m["step"]] for m in by_topic["/coverage"])
    assert any(p["role"] == "viewer" and p["exit"] == 0 for p in summary["processes"])


def test_swarm_view_attaches_to_a_running_swarm_without_the_map(cli, tmp_path):
    run_port, view_port = free_port(), free_port()
    out = tmp_path / "run"
    run = cli.start("run", "convex", "--iterations", "200", "--seed", "2", "--out", str(out), "--insecure", "--port", str(run_port), "--run-id", "watched")
    run.wait_for_output("run id watched", 60)
    view = cli.start("view", "--connect", f"tcp/127.0.0.1:{run_port}", "--run-id", "watched", "--serve", f"127.0.0.1:{view_port}")
    client = FoxgloveClient(f"ws://127.0.0.1:{view_port}", timeout=60)
    try:
        client.subscribe(TOPICS)
        got = client.collect(lambda topic, msg: topic == "/coverage" and msg["step"] >= 30, timeout=120)
    finally:
        client.close()
    assert run.wait(180) == 0, run.stderr
    _check_official(got, client)
    steps = [m["step"] for topic, _, m in got if topic == "/coverage"]
    assert steps and steps[-1] >= 30 and steps == sorted(set(steps))
    scenes = [m for topic, _, m in got if topic == "/scene"]
    assert scenes and all("map" not in {e["id"] for e in s["entities"]} for s in scenes)  # it was given no scenario
    assert any("map: not known to this viewer" in m["message"] for topic, _, m in got if topic == "/events")
    view.wait_for_output("the run is done; still serving", 30)  # it outlives the run, holding its last state
    assert view.poll() is None


def test_replay_view_plays_a_recording_from_the_step_asked(cli, convex150):
    _, out = convex150
    port = free_port()
    replay = cli.start("replay", str(out / "run.mcap"), "--view", f"127.0.0.1:{port}", "--rate", "4", "--seek", "100")
    replay.wait_for_output("once Foxglove connects", 60)
    client = FoxgloveClient(f"ws://127.0.0.1:{port}", timeout=30)
    try:
        client.subscribe(TOPICS)
        got = client.collect(lambda topic, msg: topic == "/coverage" and msg["step"] == 149, timeout=90)
    finally:
        client.close()
    _check_official(got, client)
    steps = [m["step"] for topic, _, m in got if topic == "/coverage"]
    assert steps == list(range(100, 150)), steps  # from the step asked, every step, in order
    J = json.loads((out / "summary.json").read_text())["J"]
    assert all(m["value"] == J[m["step"]] for topic, _, m in got if topic == "/coverage")
    assert [t for t, _, _ in got].count("/scene") >= 2
    replay.wait_for_output("end of the recording", 30)
