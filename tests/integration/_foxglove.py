"""Foxglove for the tests: its official message definitions, and a WebSocket protocol client.

The definitions come from the ``foxglove-sdk`` package (protobuf descriptors of
Foxglove's published schemas); a JSON message is valid when it parses strictly
into them. The client speaks the Foxglove WebSocket protocol over the
``websockets`` package: it reads ``serverInfo`` and ``advertise``, subscribes,
and decodes the binary message-data frames (opcode 1: subscription id u32,
log time u64, payload, little-endian).
"""

from __future__ import annotations

import datetime
import functools
import json
import struct
import time
import warnings
from collections.abc import Callable

__all__ = ["official", "parse_official", "FoxgloveClient"]

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]  # the SDK 0.30 speaks the first; older servers the second


@functools.lru_cache(maxsize=None)  # a descriptor pool per message would cost a quarter of a second each
def official(name: str):
    """Foxglove's own definition of ``name`` (e.g. "foxglove.SceneUpdate"): (descriptor, message class)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import foxglove.messages as fm
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(bytes(getattr(fm, name.split(".")[1]).get_schema().data))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    desc = pool.FindMessageTypeByName(name)
    return desc, message_factory.GetMessageClass(desc)


def _times(obj, desc):
    """Foxglove JSON writes time as {sec, nsec}; protobuf's JSON mapping wants RFC 3339 / '1.5s'."""
    out = {}
    for k, v in obj.items():
        field = desc.fields_by_name[k]  # KeyError: a field Foxglove does not define
        if isinstance(v, dict) and set(v) == {"sec", "nsec"} and field.message_type is not None and field.message_type.full_name.startswith("google.protobuf."):
            if field.message_type.full_name == "google.protobuf.Timestamp":
                v = datetime.datetime.fromtimestamp(v["sec"], datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S") + f".{v['nsec']:09d}Z"
            else:
                v = f"{v['sec']}.{v['nsec']:09d}s"
        elif isinstance(v, dict):
            v = _times(v, field.message_type)
        elif isinstance(v, list) and field.message_type is not None:
            v = [_times(x, field.message_type) for x in v]
        out[k] = v
    return out


def parse_official(msg: dict, name: str):
    """Parse a JSON message strictly into Foxglove's definition of ``name``; raises if it does not fit."""
    from google.protobuf import json_format

    desc, cls = official(name)
    return json_format.ParseDict(_times(msg, desc), cls(), ignore_unknown_fields=False)


class FoxgloveClient:
    """A Foxglove WebSocket client: ``connect``, ``subscribe(topics)``, then ``collect``."""

    def __init__(self, url: str, *, timeout: float = 60.0, read: bool = True) -> None:
        from websockets.sync.client import connect

        deadline = time.monotonic() + timeout
        while True:  # the server may not be up yet
            try:
                # Entered like `with connect(...) as ws` (websockets >= 17.1 warns otherwise); close() leaves it.
                self.ws = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=5, max_size=None, **({} if read else {"max_queue": 1})).__enter__()
                break
            except (OSError, TimeoutError) as exc:
                if time.monotonic() > deadline:
                    raise AssertionError(f"no Foxglove server at {url} after {timeout} s: {exc}") from exc
                time.sleep(0.2)
        self.subprotocol = self.ws.subprotocol
        self.info: dict = {}
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self._sub_topic: dict[int, str] = {}

    def _control(self, text: str) -> None:
        msg = json.loads(text)
        if msg["op"] == "serverInfo":
            self.info = msg
        elif msg["op"] == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["topic"]] = ch

    def subscribe(self, topics: list[str], timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while not set(topics) <= set(self.channels):
            if time.monotonic() > deadline:
                raise AssertionError(f"never advertised: {sorted(set(topics) - set(self.channels))} (got {sorted(self.channels)})")
            frame = self.ws.recv(timeout=max(0.1, deadline - time.monotonic()))
            if isinstance(frame, str):
                self._control(frame)
        subs = []
        for i, topic in enumerate(topics, start=1):
            self._sub_topic[i] = topic
            subs.append({"id": i, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def collect(self, until: Callable[[str, dict], bool], timeout: float) -> list[tuple[str, int, dict]]:
        """(topic, log time, message) for every message until ``until(topic, message)`` or ``timeout``."""
        out: list[tuple[str, int, dict]] = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                frame = self.ws.recv(timeout=max(0.05, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(frame, str):
                self._control(frame)
                continue
            if frame[0] != 1:
                continue  # time (2), playback state, ...
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            topic = self._sub_topic[sub]
            msg = json.loads(frame[13:])
            out.append((topic, log_time, msg))
            if until(topic, msg):
                break
        return out

    def close(self) -> None:
        self.ws.__exit__(None, None, None)
