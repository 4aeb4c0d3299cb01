"""Summaries read a recording as a stream: memory holds a chunk, never every message."""

import os
import tracemalloc

from mcap.writer import Writer

from logs.reader import read_recording, stream_recording
from logs.replay import summarize
from transport.messages import Targets


def _recording(path, *, messages=320, size=100_000):
    """An MCAP shaped like the recorder's: one raw channel of incompressible payloads, and targets."""
    import numpy as np

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="swarm-coverage")
        raw = w.register_channel("swarm/t/junk", "msgpack", 0, {"type": "raw"})
        tg = w.register_channel("swarm/t/targets", "msgpack", 0, {"type": "targets"})
        for i in range(messages):
            w.add_message(raw, i * 1000, os.urandom(size), i * 1000, i)
            t = Targets(step=i, robot_ids=("r1",), targets=np.array([[1.0, float(i)]]), J=0.5 + i * 1e-3)
            w.add_message(tg, i * 1000 + 1, t.to_msgpack(), i * 1000 + 1, i)
        w.finish()


def _peak(fn):
    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_streamed_summary_holds_one_chunk_not_the_recording(tmp_path):
    path = tmp_path / "big.mcap"
    _recording(path)
    size = path.stat().st_size  # about 32 MB
    streamed, streamed_peak = _peak(lambda: summarize(stream_recording(path)))
    held, held_peak = _peak(lambda: summarize(read_recording(path)))
    assert streamed == held and streamed["steps"] == 320 and streamed["messages"] == 640
    assert held_peak > size  # every payload in memory at once
    assert streamed_peak < size / 4, (streamed_peak, size)


def test_a_stream_is_read_once_and_then_knows_how_the_file_ended(tmp_path):
    path = tmp_path / "small.mcap"
    _recording(path, messages=3, size=10)
    stream = stream_recording(path)
    assert sum(1 for _ in stream) == 6 and stream.complete and stream.bytes_read == path.stat().st_size
    import pytest

    from swarm.domain.errors import LogError

    with pytest.raises(LogError, match="read once"):
        list(stream)


def test_the_progress_of_a_recording_still_being_written_is_read_up_to_its_last_flushed_chunk(tmp_path):
    """What ``swarm run`` reads to resume a dead coordinator: a live file, no summary or footer yet."""
    import msgpack
    import numpy as np

    from logs.replay import progress_of

    path = tmp_path / "live.mcap"
    f = open(path, "wb")
    try:
        w = Writer(f)
        w.start(profile="swarm-coverage")
        tg = w.register_channel("swarm/t/targets", "msgpack", 0, {"type": "targets"})
        alive = w.register_channel("swarm/t/alive/coordinator", "msgpack", 0, {"type": "liveliness"})
        w.add_message(alive, 0, msgpack.packb({"alive": True, "t_ns": 0}), 0, 0)
        for k in (0, 1, 2, 3, 7):  # step 7: a stray far step does not count, 4 is the next one to decide
            w.add_message(tg, k + 1, Targets(step=k, robot_ids=("r1",), targets=np.zeros((1, 2)), J=0.5).to_msgpack(), k + 1, k + 1)
        w.add_message(alive, 9, msgpack.packb({"alive": False, "t_ns": 9}), 9, 9)
        w.flush()  # what the recorder does every half second
        w.add_message(tg, 10, Targets(step=4, robot_ids=("r1",), targets=np.zeros((1, 2)), J=0.5).to_msgpack(), 10, 10)  # not flushed
        stream = stream_recording(path)
        progress = progress_of(stream)
        assert not stream.complete
        assert (progress.next_step, progress.final) == (4, False)
        assert progress.withdrawn == {"swarm/t/alive/coordinator": 1}
    finally:
        f.close()
