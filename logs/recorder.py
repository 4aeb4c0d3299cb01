"""``swarm record``: write every sample on a run's key space to one MCAP file.

One channel per key expression, message encoding ``msgpack``, a ``jsonschema``
schema per message type (chosen by key: robot states, targets, events); log
time is the receive time and publish time the sender's ``t_ns`` when the
message is a msgpack map claiming one in range (the receive time otherwise;
undecodable bytes are still recorded raw, on their channel). Liveliness changes are recorded too, on
``swarm/<run>/alive/...`` channels. Chunks end at 64 KiB or every half
second, whichever comes first, so a recorder killed mid-run loses at most
about half a second of traffic and a live file can be read up to that point.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import msgpack
from mcap.writer import CompressionType, Writer

from swarm.domain.clock import Clock, SystemClock
from swarm.domain.errors import ProtocolError
from transport import keys
from transport.bus import Bus
from transport.inbox import Inbox
from transport.messages import JSON_SCHEMAS, Event, decode

__all__ = ["Recorder", "schema_for_key", "PROFILE", "LIVELINESS_SCHEMA"]

PROFILE = "swarm-coverage"
CHUNK_SIZE = 64 * 1024
FLUSH_S = 0.5  # seconds between forced chunk ends
LIVELINESS_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "swarm.Liveliness",
    "type": "object",
    "properties": {"alive": {"type": "boolean"}, "t_ns": {"type": "integer"}},
    "required": ["alive", "t_ns"],
}


def schema_for_key(key: str) -> str:
    """Which message type a key carries: robot_state, decision, targets, coverage, event, liveliness or raw."""
    parts = key.split("/")
    if keys.parse_robot_state(key):
        return "robot_state"
    if len(parts) == 4 and parts[2:] == ["coordinator", "targets"]:
        return "targets"
    if keys.parse_decision(key):
        return "decision"
    if len(parts) == 4 and parts[2:] == ["coordinator", "coverage"]:
        return "coverage"
    if len(parts) == 4 and parts[2] == "event":
        return "event"
    if keys.parse_alive(key):
        return "liveliness"
    return "raw"


def _claimed_time(payload: bytes) -> int | None:
    """The sender's ``t_ns`` if the payload is a msgpack map claiming one the file can hold.

    Only that field is read (no full decode of a polygon to validate it): every
    message is recorded as it came, and ``swarm replay --check`` validates them.
    """
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # msgpack raises several unrelated types
        return None
    t = obj.get("t_ns") if isinstance(obj, dict) else None
    if type(t) is not int or not 0 < t < 2**64:  # a sender's clock is not trusted with the file's u64 field
        return None
    return t


class Recorder:
    """Records one run; ``run()`` until ``stop()``, SIGINT, or the run is done."""

    def __init__(
        self,
        bus: Bus,
        path: Path,
        *,
        run: str,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        until_done: int | None = None,
        clock: Clock | None = None,
        say: Callable[[str], None] | None = None,
        quiet_after: float = 10.0,
    ) -> None:
        self.say = say  # told once if nothing of the run arrives within ``quiet_after`` s
        self.quiet_after = quiet_after
        self.bus = bus
        self.path = Path(path)
        self.run_id = run
        self.metadata = metadata or {}
        self.until_done = until_done  # stop after the coordinator's and this many robots' done events
        self.clock = clock or SystemClock()
        self.inbox = Inbox(limit=None)  # every message is recorded: dropping any would defeat the recording
        self.count = 0
        self.per_channel: dict[str, int] = {}
        self._stop = threading.Event()
        self._signalled = False  # set by a signal handler: a plain flag, no lock to re-enter
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._lock = threading.Lock()  # the mcap Writer is not thread-safe

    def stop(self) -> None:
        self._stop.set()

    def _finished(self, coordinator_done: bool, done: set[str], live: set[str]) -> bool:
        """The run is over once the coordinator is done and every robot still alive said so too."""
        # With no robot alive (a replay carries no liveliness), wait for all M of them.
        return self.until_done is not None and coordinator_done and (len(done) >= self.until_done or bool(live) and live <= done)

    def _channel(self, key: str) -> int:
        cid = self._channels.get(key)
        if cid is None:
            assert self._writer is not None
            kind = schema_for_key(key)
            if kind not in self._schemas:
                if kind == "raw":
                    self._schemas[kind] = 0  # schemaless
                else:
                    schema = LIVELINESS_SCHEMA if kind == "liveliness" else JSON_SCHEMAS[kind]
                    self._schemas[kind] = self._writer.register_schema(str(schema["title"]), "jsonschema", json.dumps(schema).encode())
            cid = self._writer.register_channel(key, "msgpack", self._schemas[kind], {"type": kind})
            self._channels[key] = cid
        return cid

    def _write(self, key: str, payload: bytes, recv_ns: int) -> None:
        publish_ns = _claimed_time(payload) or recv_ns
        assert self._writer is not None
        with self._lock:
            self._writer.add_message(self._channel(key), log_time=recv_ns, data=payload, publish_time=publish_ns, sequence=self.count)
        self.count += 1
        self.per_channel[key] = self.per_channel.get(key, 0) + 1

    def run(self, *, ready: bool = True) -> int:
        """Record until stopped; returns the number of messages written.

        SIGINT and SIGTERM (on the main thread) only ask the loop to stop: the
        writer is never interrupted inside a record, and the file is finished
        (summary, footer) at a safe point.
        """
        old = _install_stop_signals(self)
        try:
            return self._run()
        finally:
            _restore_signals(old)

    def _run(self) -> int:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        # Data CRCs too: a flipped byte outside the chunks (message indexes) is then caught as well.
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD, enable_data_crcs=True)
        self._writer.start(profile=PROFILE, library="swarm-coverage recorder")
        for name, data in self.metadata.items():
            self._writer.add_metadata(name, dict(data))
        subs = [
            self.bus.subscribe(keys.run_space(self.run_id), lambda k, p: self.inbox.put("msg", (k, p, self.clock.now_ns()))),
            self.bus.watch_tokens(keys.alive_all(self.run_id), lambda k, up: self.inbox.put("alive", (k, up, self.clock.now_ns()))),
        ]
        token = self.bus.declare_token(keys.alive(self.run_id, "recorder"))
        done_robots: set[str] = set()
        live_robots: set[str] = set()
        coordinator_done = False
        try:
            self.bus.publish(
                keys.event(self.run_id, "recorder"),
                Event(kind="ready", source="recorder", detail=str(self.path), t_ns=self.clock.now_ns()).to_msgpack(),
            )
            last_flush = started = time.monotonic()
            heard = False  # anything of the run other than our own messages
            while not (self._signalled or self._stop.is_set()):
                item = self.inbox.get(0.2)
                if item is not None and not item[1][0].endswith("/recorder"):
                    heard = True
                if not heard and self.say is not None and time.monotonic() - started >= self.quiet_after:
                    self.say(
                        f"recorder: nothing on {keys.run_space(self.run_id)} after {self.quiet_after:g} s: is --run-id {self.run_id!r} right?"
                        " ('swarm run' prints its run id first; its processes talk TLS, so --secure OUT/certs too)"
                    )
                    heard = True  # said once
                if time.monotonic() - last_flush >= FLUSH_S:
                    # Close the chunk in progress: a recorder killed now loses at most FLUSH_S of traffic.
                    with self._lock:
                        self._writer.flush()
                    last_flush = time.monotonic()
                if item is None:
                    continue
                kind, (key, value, recv_ns) = item
                if kind == "alive":
                    payload = msgpack.packb({"alive": bool(value), "t_ns": recv_ns})
                    self._write(key, payload, recv_ns)
                    parsed = keys.parse_alive(key)
                    if parsed and parsed[0] == "robot" and parsed[1]:
                        (live_robots.add if value else live_robots.discard)(parsed[1])
                    if self._finished(coordinator_done, done_robots, live_robots):
                        break
                    continue
                self._write(key, value, recv_ns)
                if self.until_done is not None and schema_for_key(key) == "event":
                    try:
                        ev = decode(value)
                    except ProtocolError:
                        continue
                    if isinstance(ev, Event) and ev.kind in ("done", "error") and ev.source == keys.parse_event(key):  # the key is the sender
                        if ev.source == "coordinator":
                            coordinator_done = True
                            if ev.kind == "error":
                                break
                        elif ev.source != "recorder":
                            done_robots.add(ev.source)
                    if self._finished(coordinator_done, done_robots, live_robots):
                        break
        except KeyboardInterrupt:
            pass
        finally:
            for s in subs:
                s.close()
            token.close()
            # Whatever already arrived is written before the file is closed.
            while (item := self.inbox.get(0.0)) is not None:
                kind, (key, value, recv_ns) = item
                if kind == "msg":
                    self._write(key, value, recv_ns)
            with self._lock:
                self._writer.finish()
            self._file.close()
        return self.count


def _install_stop_signals(rec: Recorder) -> dict[int, Any]:
    """SIGINT and SIGTERM ask ``rec`` to stop (only SIGKILL leaves a file without its summary).

    The handler only sets a flag: signals arriving in a burst run it inside
    itself, where anything taking a lock (``Event.set``) recurses until it dies.
    """
    if threading.current_thread() is not threading.main_thread():
        return {}

    def on_signal(signum: int, frame: object) -> None:
        rec._signalled = True

    return {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}


def _restore_signals(old: dict[int, Any]) -> None:
    for sig, handler in old.items():
        signal.signal(sig, handler)


def default_metadata(scenario_text: str, *, seed: int, command: list[str], extra: Mapping[str, str] | None = None) -> dict[str, dict[str, str]]:
    from swarm.domain import __version__

    return {
        "scenario": {"toml": scenario_text},
        "run": {
            "seed": str(seed),
            "version": __version__,
            "command": json.dumps(command),
            "pid": str(os.getpid()),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            **dict(extra or {}),
        },
    }
