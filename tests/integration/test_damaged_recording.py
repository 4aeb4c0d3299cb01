"""Damaged recordings: every kind of damage is reported as what it is, and --check never passes one.

The file is a real run's MCAP (the session's ``convex150``); the damage is
placed by parsing the file's own records, so each case hits what it names.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.records import Chunk, DataEnd, MessageIndex
from mcap.stream_reader import StreamReader

from logs.reader import CorruptRecording, read_recording, stream_recording
from swarm.domain.errors import LogError

pytestmark = pytest.mark.integration

_FOOTER = 29  # opcode, length, summary_start, summary_offset_start, summary_crc
_MAGIC = 8


def _layout(path: Path) -> dict[str, int]:
    """Byte offsets in ``path``: the second chunk's start and payload start, DataEnd, the summary."""
    chunks: list[tuple[int, Chunk]] = []
    data_end = index = -1
    with open(path, "rb") as f:
        records = iter(StreamReader(f, emit_chunks=True).records)
        while True:
            at = f.tell()
            try:
                record = next(records)
            except StopIteration:
                break
            if isinstance(record, Chunk):
                chunks.append((at, record))
            elif isinstance(record, DataEnd):
                data_end = at
            elif isinstance(record, MessageIndex) and index < 0 and len(record.records) >= 4:
                index = at + 1 + 8 + 2 + 4 + 8  # inside its (log time, offset) pairs
    data = path.read_bytes()
    at, chunk = chunks[1] if len(chunks) > 1 else chunks[0]
    header = 1 + 8 + 8 + 8 + 8 + 4 + 4 + len(chunk.compression) + 8  # up to the compressed records
    footer = len(data) - _MAGIC - _FOOTER
    (summary_start,) = struct.unpack_from("<Q", data, footer + 9)
    length = struct.unpack_from("<Q", data, at + 1)[0]
    return {
        "chunk": at,
        "payload": at + header,
        "payload_len": len(chunk.data),
        "after_chunk": at + 9 + length,  # the first message index of that chunk
        "index": index,
        "data_end": data_end,
        "summary": summary_start,
        "footer": footer,
        "size": len(data),
    }


def _flip(offset: int) -> Callable[[bytearray], None]:
    def mutate(b: bytearray) -> None:
        b[offset] ^= 0x5A

    return mutate


@pytest.fixture(scope="module")
def recording(convex150) -> tuple[Path, dict[str, int]]:
    proc, out = convex150
    assert proc.returncode == 0, proc.stderr
    path = out / "run.mcap"
    assert read_recording(path).complete
    return path, _layout(path)


CASES: dict[str, Callable[[dict[str, int]], tuple[Callable[[bytearray], None], str, str]]] = {
    # name: layout -> (mutation, where the damage is reported (layout key), words in the message)
    "chunk data": lambda L: (_flip(L["payload"] + L["payload_len"] // 2), "chunk", "Chunk"),
    "chunk CRC": lambda L: (_flip(L["chunk"] + 1 + 8 + 24 + 1), "chunk", "Chunk CRC mismatch"),
    "zstd header": lambda L: (_flip(L["payload"]), "chunk", "Chunk"),
    "record length": lambda L: (_flip(L["chunk"] + 8), "chunk", "length"),
    "message index": lambda L: (_flip(L["index"]), "data_end", "DataEnd CRC mismatch"),
    "summary": lambda L: (_flip(L["summary"] + 12), "summary", "summary CRC mismatch"),
    "footer": lambda L: (_flip(L["footer"] + 3), "footer", "footer"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_damage_is_named_with_its_offset_and_check_fails(case, recording, tmp_path, cli):
    path, layout = recording
    mutate, where, words = CASES[case](layout)
    data = bytearray(path.read_bytes())
    mutate(data)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))

    with pytest.raises(CorruptRecording) as err:
        read_recording(bad)
    assert words in str(err.value)
    if where != "footer":
        assert err.value.offset == layout[where], str(err.value)
    with pytest.raises(CorruptRecording) as streamed:  # the summary's one-pass reader checks the same
        for _ in stream_recording(bad):
            pass
    assert str(streamed.value) == str(err.value)

    res = cli.run("replay", str(bad), "--check")
    assert res.returncode == 1, res.stdout + res.stderr
    assert "corrupt recording at byte" in res.stderr and "Traceback" not in res.stderr
    assert "verified" not in res.stdout
    res = cli.run("replay", str(bad))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_an_empty_or_foreign_file_is_named_not_traced(recording, tmp_path, cli):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    res = cli.run("replay", str(empty), "--check")
    assert res.returncode == 2 and "empty file (0 bytes)" in res.stderr and "Traceback" not in res.stderr
    foreign = tmp_path / "notes.mcap"
    foreign.write_bytes(b"PK\x03\x04 this is a zip, not a recording")
    res = cli.run("replay", str(foreign))
    assert res.returncode == 2 and "not an MCAP file" in res.stderr and "Traceback" not in res.stderr


def test_truncations_are_cut_short_never_corrupt_and_never_verified_as_whole(recording, tmp_path):
    path, layout = recording
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    offsets = sorted({9, 40, layout["chunk"] + 5, layout["payload"] + 7, layout["after_chunk"] + 3, layout["data_end"] + 2, layout["summary"] + 30, layout["size"] - 3})
    for n in offsets:
        cut.write_bytes(data[:n])
        try:
            rec = read_recording(cut)
        except CorruptRecording as exc:  # pragma: no cover - the failure this test exists for
            pytest.fail(f"cut at {n} reported as corruption: {exc}")
        except LogError:
            continue  # nothing whole yet
        assert not rec.complete, n
        stream = stream_recording(cut)
        assert sum(1 for _ in stream) == len(rec.messages) and not stream.complete and stream.bytes_read == rec.bytes_read, n


def test_an_undamaged_recording_still_verifies(recording, cli):
    path, _ = recording
    res = cli.run("replay", str(path), "--check")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "verified" in res.stdout
