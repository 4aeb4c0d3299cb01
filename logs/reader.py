"""Reading recordings: every message of a run's MCAP file, also of a file cut short.

A file whose recorder was killed has no summary section; it is then read
record by record with the streaming reader up to the last complete record,
and ``Recording.complete`` is False. ``read_recording`` holds every message;
``stream_recording`` yields them one at a time (one chunk in memory), for a
summary of a run of any length.

Every CRC the file carries is checked: each chunk's (of its uncompressed
records), the data section's (in the DataEnd record) and the summary's (in the
footer). A damaged file raises :class:`CorruptRecording`, naming the byte
offset of the first record that does not check out, never a foreign exception:
a file that ends in the MCAP magic but whose records do not reach it is
damaged, not cut short.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.data_stream import EndOfFile
from mcap.exceptions import RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from swarm.domain.errors import LogError

__all__ = ["CorruptRecording", "Recorded", "Recording", "RecordingStream", "read_recording", "stream_recording"]

MAGIC = b"\x89MCAP0\r\n"
_FOOTER = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, summary_crc


class CorruptRecording(LogError):
    """A recording whose bytes are damaged; ``offset`` is where the first bad record starts."""

    def __init__(self, path: Path, offset: int, what: str) -> None:
        self.path, self.offset, self.what = path, offset, what
        super().__init__(f"{path}: corrupt recording at byte {offset}: {what}")


@dataclass(frozen=True, slots=True)
class Recorded:
    topic: str  # the key expression
    kind: str  # robot_state, targets, event, liveliness, raw
    log_time: int  # receive time, ns
    publish_time: int  # sender's time, ns
    sequence: int
    data: bytes


@dataclass
class Recording:
    path: Path
    messages: list[Recorded] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = True  # False: the file was cut short (no footer); what is here was recovered
    bytes_read: int = 0

    def __iter__(self) -> Iterator[Recorded]:
        return iter(self.messages)

    def of_kind(self, kind: str) -> Iterator[Recorded]:
        return (m for m in self.messages if m.kind == kind)

    def topics(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for m in self.messages:
            counts[m.topic] = counts.get(m.topic, 0) + 1
        return counts


def read_recording(path: str | Path) -> Recording:
    """Every message in file order (the recorder writes in receive order).

    Raises :class:`LogError` if the file is missing, empty or not MCAP, and
    :class:`CorruptRecording` if a CRC or a record does not check out.
    """
    stream = stream_recording(path)
    messages = list(stream)
    return Recording(path=stream.path, messages=messages, metadata=stream.metadata, complete=stream.complete, bytes_read=stream.bytes_read)


def stream_recording(path: str | Path) -> RecordingStream:
    """The messages of a recording one at a time, in file order, without holding them all.

    The same checks as :func:`read_recording`: a missing, empty or non-MCAP
    file raises :class:`LogError` here, a damaged footer or summary raises
    :class:`CorruptRecording` here; a damaged record raises it while iterating,
    when the reader reaches it.
    """
    return RecordingStream(Path(path))


class RecordingStream:
    """One pass over a recording's messages (see :func:`stream_recording`).

    ``metadata``, ``complete`` and ``bytes_read`` are final once the iteration
    has ended; memory holds one chunk of the file at a time.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.metadata: dict[str, dict[str, str]] = {}
        self.complete = False
        self.bytes_read = 0
        self._started = False
        with _opened(path) as f:
            self._size, self._sealed = _check_ends(path, f)

    def __iter__(self) -> Iterator[Recorded]:
        if self._started:
            raise LogError(f"{self.path}: a recording stream is read once; open it again")
        self._started = True
        with _opened(self.path) as f:
            yield from self._messages(f)

    def _messages(self, f: BinaryIO) -> Iterator[Recorded]:
        p, size, sealed = self.path, self._size, self._sealed
        channels: dict[int, Channel] = {}
        schemas: dict[int, Schema] = {}
        saw_footer = False
        saw_message = False
        records = iter(StreamReader(f, skip_magic=False, validate_crcs=True, record_size_limit=size).records)
        while True:
            at = f.tell()
            try:
                record = next(records)
            except StopIteration:
                break
            except CRCValidationError as exc:
                what = type(exc.record).__name__
                raise CorruptRecording(p, at, f"{what} CRC mismatch (stored {exc.expected:#010x}, computed {exc.actual:#010x})") from exc
            except (EndOfFile, EOFError, struct.error, RecordLengthLimitExceeded) as exc:  # the file ends inside a record
                if sealed:
                    raise CorruptRecording(p, at, "a record runs past the end of the file (a damaged record length or opcode)") from exc
                break  # cut short: keep every whole record before the cut
            except Exception as exc:  # the parser's view of damaged bytes (zstd, lz4, lengths, utf-8, ...)
                raise CorruptRecording(p, at, f"undecodable {_record_name(f, at)} record ({type(exc).__name__}: {exc})") from exc
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is None:
                    continue
                saw_message = True
                yield Recorded(
                    topic=ch.topic,
                    kind=ch.metadata.get("type", "raw"),
                    log_time=record.log_time,
                    publish_time=record.publish_time,
                    sequence=record.sequence,
                    data=bytes(record.data),
                )
            elif isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
            elif type(record).__name__ == "Footer":
                saw_footer = True
        if not saw_message and not channels and not saw_footer:
            raise LogError(f"{p}: not a readable MCAP file: no complete record after the magic bytes ({size} bytes)")
        self.bytes_read = f.tell()
        self.complete = saw_footer and sealed  # whole only up to the closing magic bytes


@contextmanager
def _opened(p: Path) -> Iterator[BinaryIO]:
    """The recording opened for reading; LogError if it is missing, not a file or unreadable."""
    try:
        if not p.exists():
            raise LogError(f"{p}: no such recording")
        if not p.is_file():
            raise LogError(f"{p}: not a regular file")
        f = open(p, "rb")
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    with f:
        try:
            yield f
        except OSError as exc:
            raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from exc


def _check_ends(p: Path, f: BinaryIO) -> tuple[int, bool]:
    """The file's size and whether it is sealed (ends in the magic); the summary's CRC checked if so."""
    size = os.fstat(f.fileno()).st_size
    if size == 0:
        raise LogError(f"{p}: empty file (0 bytes), not an MCAP recording")
    if f.read(len(MAGIC)) != MAGIC[: min(size, len(MAGIC))] or size < len(MAGIC):
        raise LogError(f"{p}: not an MCAP file (it does not start with the MCAP magic bytes)")
    f.seek(size - len(MAGIC))
    sealed = size >= 2 * len(MAGIC) + _FOOTER and f.read(len(MAGIC)) == MAGIC
    if sealed:
        _check_summary(p, f, size)
    f.seek(0)
    return size, sealed


def _record_name(f: BinaryIO, at: int) -> str:
    """The name of the record type whose opcode is at byte ``at`` ("Chunk"), or its opcode."""
    f.seek(at)
    op = f.read(1)
    try:
        return Opcode(op[0]).name.title().replace("_", "") if op else "truncated"
    except ValueError:
        return f"unknown (opcode {op[0]:#04x})"


def _check_summary(p: Path, f: BinaryIO, size: int) -> None:
    """The footer's CRC of the summary section (summary start to the CRC field)."""
    f.seek(size - len(MAGIC) - _FOOTER)
    footer = f.read(_FOOTER)
    opcode, length, summary_start, _, stored = struct.unpack("<BQQQI", footer)
    at = size - len(MAGIC) - _FOOTER
    if opcode != 0x02 or length != _FOOTER - 9:
        raise CorruptRecording(p, at, f"damaged footer (opcode {opcode:#04x}, length {length})")
    if summary_start == 0 or stored == 0:
        return  # no summary, or its CRC was not computed
    end = size - len(MAGIC) - 4
    if not len(MAGIC) <= summary_start < end:
        raise CorruptRecording(p, at, f"footer points the summary at byte {summary_start}, outside the file")
    f.seek(summary_start)
    computed = zlib.crc32(f.read(end - summary_start))
    if computed != stored:
        raise CorruptRecording(p, summary_start, f"summary CRC mismatch (stored {stored:#010x}, computed {computed:#010x})")
