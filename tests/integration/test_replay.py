"""Replay, verification and figures from a real recording."""

import json
import shutil
import struct

import msgpack
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from logs.reader import read_recording
from transport.messages import Targets, decode

from _procs import wait_until

pytestmark = pytest.mark.integration


def _tamper_one_J(src, dst, step):
    """Copy an MCAP, changing the J of one targets message (by 1e-6)."""
    _copy(src, dst, step, lambda t: [Targets(t.step, t.robot_ids, t.targets, t.J + 1e-6, t.final, t.t_ns)])


def _copy(src, dst, step, instead):
    """Copy an MCAP, writing ``instead(t)`` (a list of Targets) in place of the targets ``t`` of one step."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start(profile="swarm-coverage")
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding, schemas.get(channel.schema_id, 0), channel.metadata)
            out = [message.data]
            if channel.metadata.get("type") == "targets":
                t = Targets.from_msgpack(message.data)
                if t.step == step:
                    out = [u.to_msgpack() for u in instead(t)]
            for data in out:
                w.add_message(channels[channel.id], message.log_time, data, message.publish_time, message.sequence)
        w.finish()


def test_check_verifies_a_fresh_run_and_catches_a_tampered_J(cli, convex150, tmp_path):
    proc, out = convex150
    assert proc.returncode == 0, proc.stderr
    ok = cli.run("replay", str(out / "run.mcap"), "--check")
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.strip() == "verified 150 steps"
    bad = tmp_path / "tampered.mcap"
    _tamper_one_J(out / "run.mcap", bad, step=70)
    res = cli.run("replay", str(bad), "--check")
    assert res.returncode == 1, res.stdout + res.stderr
    assert "step 70" in res.stdout
    assert "Traceback" not in res.stderr


def test_check_verifies_every_targets_message_of_a_step_not_only_the_first(cli, convex150, tmp_path):
    """A step's targets recorded twice (re-sent, or decided again after a resume) must be one decision."""
    import numpy as np

    proc, out = convex150
    assert proc.returncode == 0, proc.stderr
    again = tmp_path / "again.mcap"  # the same decision once more, later (its own time): still verified
    _copy(out / "run.mcap", again, 70, lambda t: [t, Targets(t.step, t.robot_ids, t.targets, t.J, t.final, t.t_ns + 1)])
    ok = cli.run("replay", str(again), "--check")
    assert ok.returncode == 0 and ok.stdout.strip() == "verified 150 steps", ok.stdout + ok.stderr
    other = tmp_path / "other.mcap"  # a different decision recorded after the verified one: caught
    _copy(out / "run.mcap", other, 70, lambda t: [t, Targets(t.step, t.robot_ids, t.targets + np.float64(0.01), t.J, t.final, t.t_ns)])
    res = cli.run("replay", str(other), "--check")
    assert res.returncode == 1, res.stdout + res.stderr
    assert "step 70: targets recorded again for the step differ" in res.stdout


@pytest.mark.parametrize("rate", ["0", "20"])
def test_publish_loses_nothing(cli, convex150, tmp_path, rate):
    from swarm.app.launcher import free_port

    _, out = convex150
    port = free_port()
    copy = tmp_path / "replayed.mcap"
    recorder = cli.start("record", "--run-id", "replayed", "--out", str(copy), "--listen", f"tcp/127.0.0.1:{port}", "--until-done", "4")
    pub = cli.run(
        "replay", str(out / "run.mcap"), "--publish", "--rate", rate, "--run-id", "replayed",
        "--connect", f"tcp/127.0.0.1:{port}", "--wait-for", "recorder",
    )  # fmt: skip
    assert pub.returncode == 0, pub.stderr
    recorder.wait(60)  # it stops by itself once the replayed "done" events are in
    assert recorder.returncode == 0
    original = read_recording(out / "run.mcap")
    replayed = read_recording(copy)

    def per_channel(rec, run):
        chans = {}
        for m in rec.messages:
            if m.kind == "liveliness":
                continue
            _, _, *rest = m.topic.split("/")
            chans.setdefault("/".join(rest), []).append(m.data)
        return chans

    a = per_channel(original, None)
    b = per_channel(replayed, None)
    b.pop("event/recorder", None)  # the new recorder's own "ready"
    a.pop("event/recorder", None)
    assert a.keys() == b.keys()
    for chan in a:
        assert a[chan] == b[chan], f"channel {chan}: {len(a[chan])} recorded, {len(b[chan])} replayed"
    assert sum(len(v) for v in a.values()) == int(pub.stdout.split()[1]) - 1

    # Liveliness comes back too, as tokens: every process of the run but the recorder was seen up.
    def up(rec):
        return {m.topic.split("/", 2)[2] for m in rec.messages if m.kind == "liveliness" and msgpack.unpackb(m.data)["alive"] and not m.topic.endswith("/recorder")}

    assert up(original) and up(replayed) == up(original)


def test_a_recording_cut_short_still_replays(cli, convex150, tmp_path):
    _, out = convex150
    data = (out / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    res = cli.run("replay", str(cut))
    assert res.returncode == 0, res.stderr
    assert "recording cut short" in res.stdout + res.stderr
    rec = read_recording(cut)
    assert not rec.complete and 0 < len(rec.messages) < len(read_recording(out / "run.mcap").messages)


def test_a_recording_cut_anywhere_reads_up_to_the_cut_or_fails_cleanly(convex150, tmp_path):
    from swarm.domain.errors import LogError

    _, out = convex150
    data = (out / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    for n in range(0, len(data), max(1, len(data) // 300)):  # inside headers, chunks, message indexes, the summary
        cut.write_bytes(data[:n])
        try:
            rec = read_recording(cut)
        except LogError:
            continue  # nothing readable yet: a clear error, never a traceback
        assert not rec.complete


def test_report_writes_a_figure_from_mcap_and_from_summary(cli, convex150, tmp_path):
    _, out = convex150
    for src, name in ((out / "run.mcap", "a.png"), (out / "summary.json", "b.png")):
        res = cli.run("report", str(src), "-o", str(tmp_path / name))
        assert res.returncode == 0, res.stderr
        png = (tmp_path / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        width, height = struct.unpack(">II", png[16:24])
        assert width > 1000 and height > 500


def _schema_fields(schema):
    return set(schema.get("properties", {}))


def test_foxglove_export_validates_against_the_official_schemas(cli, convex150, tmp_path):
    import json

    import jsonschema

    from _foxglove import official, parse_official

    _, out = convex150
    fox = tmp_path / "foxglove.mcap"
    res = cli.run("replay", str(out / "run.mcap"), "--export-foxglove", str(fox))
    assert res.returncode == 0, res.stderr
    desc, _ = official("foxglove.SceneUpdate")
    with open(fox, "rb") as f:
        reader = make_reader(f)
        counts = {}
        steps = []
        validators = {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            registered = json.loads(schema.data)
            msg = json.loads(message.data)
            if schema.id not in validators:  # checking the schema itself once, not per message
                jsonschema.Draft202012Validator.check_schema(registered)
                validators[schema.id] = jsonschema.Draft202012Validator(registered)
            validators[schema.id].validate(msg)
            if channel.topic in ("/scene", "/explored"):
                assert schema.name == "foxglove.SceneUpdate"
                # Our registered schema has exactly Foxglove's fields, at every level we use ...
                assert _schema_fields(registered) == {f.name for f in desc.fields}
                ent_desc = desc.fields_by_name["entities"].message_type
                assert _schema_fields(registered["properties"]["entities"]["items"]) == {f.name for f in ent_desc.fields}
                # ... and the message parses strictly into Foxglove's own definition.
                parse_official(msg, "foxglove.SceneUpdate")
            if channel.topic == "/scene":
                robots = [e for e in msg["entities"] if e["id"].startswith("robot/")]
                assert len(robots) == 4 and all(e["spheres"] and e["texts"] and len(e["lines"]) == 2 for e in robots)  # polygon and range circle
                assert {e["id"] for e in msg["entities"]} >= {"map", "coverage"}
            elif channel.topic == "/events":
                assert schema.name == "foxglove.Log"
                parse_official(msg, "foxglove.Log")
            elif channel.topic == "/coverage":
                assert set(msg) == {"timestamp", "value", "step", "robots"}
                steps.append(msg["step"])
    assert counts["/scene"] == counts["/coverage"] == 150 and steps == list(range(150))
    assert 15 <= counts["/explored"] <= 16 and counts["/events"] >= 10  # every 10th step and the last; ready, done, ...


def test_replay_summary_reads_like_mcap_info(cli, convex150):
    _, out = convex150
    res = cli.run("replay", str(out / "run.mcap"))
    assert res.returncode == 0, res.stderr
    text = res.stdout
    for line in ("size:", "complete (summary and CRCs checked)", "duration:", "start:", "compression: zstd:", "messages:", "steps:       150", "dropped:     none", "robots lost: none"):
        assert line in text, (line, text)
    rows = [r.split() for r in text.splitlines() if r.strip().endswith("/robot/r1/state")]
    assert len(rows) == 1 and rows[0][0] == "150" and float(rows[0][1]) > 0 and rows[0][2] == "robot_state", rows
    js = json.loads(cli.run("replay", str(out / "run.mcap"), "--json").stdout)
    from logs.reader import stream_recording
    from logs.replay import summarize

    assert js == summarize(read_recording(out / "run.mcap")) == summarize(stream_recording(out / "run.mcap"))  # one pass, same facts
    assert js["channel_info"][next(t for t in js["channels"] if t.endswith("/robot/r1/state"))]["count"] == 150
    assert js["compression"] == ["zstd"] and js["duration_s"] > 0


def test_export_foxglove_into_a_directory_is_refused(cli, convex150, tmp_path):
    _, out = convex150
    res = cli.run("replay", str(out / "run.mcap"), "--export-foxglove", str(tmp_path))
    assert res.returncode == 2 and "is a directory" in res.stderr and "Traceback" not in res.stderr, res.stderr
