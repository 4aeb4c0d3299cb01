"""Replay, verification and figures from a real recording."""

import shutil
import struct

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from logs.reader import read_recording
from transport.messages import Targets, decode

from _procs import wait_until

pytestmark = pytest.mark.integration


def _tamper_one_J(src, dst, step):
    """Copy an MCAP, changing the J of one targets message (by 1e-6)."""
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
            data = message.data
            if channel.metadata.get("type") == "targets":
                t = Targets.from_msgpack(data)
                if t.step == step:
                    data = Targets(t.step, t.robot_ids, t.targets, t.J + 1e-6, t.final, t.t_ns).to_msgpack()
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


@pytest.mark.parametrize("rate", ["0", "20"])
def test_publish_loses_nothing(cli, convex150, tmp_path, rate):
    from swarm.launcher import free_port

    _, out = convex150
    port = free_port()
    copy = tmp_path / "replayed.mcap"
    recorder = cli.start("record", "--run-id", "replayed", "--out", str(copy), "--listen", f"tcp/127.0.0.1:{port}", "--until-done", "4")
    pub = cli.run(
        "replay", str(out / "run.mcap"), "--publish", "--rate", rate, "--run-id", "replayed",
        "--connect", f"tcp/127.0.0.1:{port}", "--wait-for", "recorder",
    )  # fmt: skip
    assert pub.returncode == 0, pub.stderr
    recorder.wait(timeout=60)  # it stops by itself once the replayed "done" events are in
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


def test_report_writes_a_figure_from_mcap_and_from_summary(cli, convex150, tmp_path):
    _, out = convex150
    for src, name in ((out / "run.mcap", "a.png"), (out / "summary.json", "b.png")):
        res = cli.run("report", str(src), "-o", str(tmp_path / name))
        assert res.returncode == 0, res.stderr
        png = (tmp_path / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        width, height = struct.unpack(">II", png[16:24])
        assert width > 1000 and height > 500
