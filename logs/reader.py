"""Reading recordings: every message of a run's MCAP file, also of a file cut short.

A file whose recorder was killed has no summary section; it is then read
record by record with the streaming reader up to the last complete record,
and ``Recording.complete`` is False.
"""

from __future__ import annotations

import struct

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from swarm.domain.errors import LogError

__all__ = ["Recorded", "Recording", "read_recording"]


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

    def of_kind(self, kind: str) -> Iterator[Recorded]:
        return (m for m in self.messages if m.kind == kind)

    def topics(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for m in self.messages:
            counts[m.topic] = counts.get(m.topic, 0) + 1
        return counts


def read_recording(path: str | Path) -> Recording:
    """Every message in file order (the recorder writes in receive order)."""
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such recording")
    rec = Recording(path=p)
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    saw_footer = False
    try:
        with open(p, "rb") as f:
            try:
                for record in StreamReader(f, skip_magic=False).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Message):
                        ch = channels.get(record.channel_id)
                        if ch is None:
                            continue
                        rec.messages.append(
                            Recorded(
                                topic=ch.topic,
                                kind=ch.metadata.get("type", "raw"),
                                log_time=record.log_time,
                                publish_time=record.publish_time,
                                sequence=record.sequence,
                                data=bytes(record.data),
                            )
                        )
                    elif isinstance(record, Metadata):
                        rec.metadata[record.name] = dict(record.metadata)
                    elif type(record).__name__ == "Footer":
                        saw_footer = True
            except (McapError, EOFError, ValueError, OSError, struct.error) as exc:  # struct.error: a record cut inside a field
                if not rec.messages and not channels:
                    raise LogError(f"{p}: not a readable MCAP file: {exc}") from exc
            rec.bytes_read = f.tell()
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc}") from exc
    rec.complete = saw_footer
    return rec
