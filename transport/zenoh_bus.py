"""The real bus: one Zenoh session per process.

Configuration is explicit: peer mode, multicast scouting off, the given
listen/connect endpoints (every process listens on an ephemeral loopback port
and connects to the hub, so the peers gossip into a full mesh), a short
liveliness lease, and ``CongestionControl.BLOCK`` for every publication so
control traffic is never dropped. A user's Zenoh config file is applied first
and the explicit options on top; with ``secure`` (see :mod:`transport.security`)
the session is mutual TLS only, under access control, whatever the file says.
"""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from swarm.domain.errors import TransportError
from transport.bus import Callback, Closeable, LivenessCallback
from transport.security import SecureConfig
from transport.security import settings as secure_settings

__all__ = ["ZenohOptions", "ZenohBus"]


@dataclass(frozen=True)
class ZenohOptions:
    """How to open a session; the same binaries run on one host or across hosts."""

    listen: Sequence[str] = ("tcp/127.0.0.1:0",)
    connect: Sequence[str] = ()
    mode: str = "peer"
    config_file: Path | None = None
    lease_ms: int = 2000  # a hung peer's liveliness is lost after about this long (a killed one at once)
    extra: dict[str, object] = field(default_factory=dict)  # more "path": value overrides
    secure: SecureConfig | None = None  # mutual TLS + access control; endpoints must then be tls/...

    def to_config(self) -> zenoh.Config:
        for flag, endpoints in (("--listen", self.listen), ("--connect", self.connect)):
            for ep in endpoints:
                check_endpoint(ep, flag=flag)
        try:
            conf = zenoh.Config.from_file(str(self.config_file)) if self.config_file else zenoh.Config()
        except Exception as exc:
            raise TransportError(f"--zenoh-config {self.config_file}: cannot load: {exc}") from exc
        settings: dict[str, object] = {
            "mode": self.mode,
            "scouting/multicast/enabled": False,
            "listen/endpoints": list(self.listen),
            "connect/endpoints": list(self.connect),
            "transport/link/tx/lease": self.lease_ms,
            "transport/link/tx/keep_alive": 4,
            # Our messages are a few KB: shared-memory segments (16 MiB per publisher, mapped
            # by every receiver) cost far more memory than they save in copies.
            "transport/shared_memory/enabled": False,
        }
        settings.update(self.extra)
        if self.secure is not None:
            plain = [e for e in (*self.listen, *self.connect) if not e.startswith("tls/")]
            if plain:
                raise TransportError(f"--secure: every endpoint must be tls/HOST:PORT, got {', '.join(plain)}")
            settings.update(secure_settings(self.secure))  # last, so nothing can weaken it
        for key, value in settings.items():
            try:
                conf.insert_json5(key, json.dumps(value))
            except Exception as exc:
                raise TransportError(f"zenoh config {key} = {value!r}: {_clean(str(exc))}") from exc
        return conf


_ENDPOINT = re.compile(r"^(?P<proto>[a-z0-9-]+)/(?P<addr>[^?#]+)(?:[?#].*)?$")
_INET = ("tcp", "udp", "tls", "quic", "ws")
_RUST_PLACE = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")


def _clean(message: str) -> str:
    """A Zenoh error without the Rust source locations it carries."""
    return _RUST_PLACE.sub("", message).strip()


def check_endpoint(endpoint: str, *, flag: str = "endpoint") -> None:
    """Raise TransportError naming ``flag`` unless ``endpoint`` is PROTOCOL/HOST:PORT (or another Zenoh locator)."""
    m = _ENDPOINT.match(endpoint)
    example = "e.g. tcp/127.0.0.1:7447 (or tls/HOST:PORT with --secure)"
    if m is None:
        raise TransportError(f"{flag} {endpoint!r}: an endpoint is PROTOCOL/HOST:PORT, {example}")
    if m["proto"] not in _INET:
        return  # unix sockets, serial, ...: Zenoh checks those itself
    host, sep, port = m["addr"].rpartition(":")
    if not sep or not host or not port.isdigit():
        raise TransportError(f"{flag} {endpoint!r}: expected {m['proto']}/HOST:PORT, {example}")
    if not 0 <= int(port) <= 65535 or (flag == "--connect" and int(port) == 0):
        raise TransportError(f"{flag} {endpoint!r}: port {port} is out of range ({'1' if flag == '--connect' else '0'}-65535)")


class _Closer:
    def __init__(self, declare: Callable[[], object]) -> None:
        self._declare = declare  # declares it, on the bus's present session (again after ZenohBus.reopen)
        self._obj: object | None = declare()
        self._lock = threading.Lock()

    def redeclare(self) -> None:
        """Declare it again (its session was replaced); a closed handle stays closed."""
        with self._lock:
            if self._obj is not None:
                self._obj = self._declare()

    @property
    def closed(self) -> bool:
        return self._obj is None

    def close(self) -> None:
        with self._lock:
            obj, self._obj = self._obj, None
        if obj is not None:
            try:
                obj.undeclare()  # type: ignore[attr-defined]
            except Exception:
                pass  # the session may already be closed


class ZenohBus:
    """A :class:`transport.bus.Bus` over one Zenoh session. Close it (or use ``with``)."""

    def __init__(self, options: ZenohOptions | None = None) -> None:
        self.options = options or ZenohOptions()
        try:
            self.session = zenoh.open(self.options.to_config())
        except TransportError:
            raise
        except Exception as exc:
            text = _clean(str(exc))
            if "in use" in text.lower():
                raise TransportError(f"--listen {', '.join(self.options.listen)}: the address is already in use (another process listens there)") from exc
            raise TransportError(f"cannot open a Zenoh session (listen {list(self.options.listen)}, connect {list(self.options.connect)}): {text}") from exc
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._lock = threading.Lock()
        self._handles: list[_Closer] = []

    def reopen(self) -> bool:
        """Open a new session (a new Zenoh id) with the same options, declare every open handle on it, close the old one.

        For a link that came back without its routes: over a healed client link a
        robot once heard no state for the rest of the run, even after declaring its
        subscriptions again on the same session, while its own messages got through.
        False, the old session kept, if it has no link (still reconnecting) or the
        new one cannot be opened (a fixed listening port the old session holds).
        """
        if not self.linked():
            return False  # the link is still down: the old session is reconnecting, a new one would do no better
        try:
            new = zenoh.open(self.options.to_config())
        except Exception:
            return False
        with self._lock:
            old, self.session = self.session, new
            self._drop_publishers()
            handles = [h for h in self._handles if not h.closed]
        for h in handles:
            h.redeclare()
        try:
            old.close()
        except Exception:
            pass
        return True

    def linked(self) -> bool:
        """Whether this session has a link to at least one other peer or router."""
        info = self.session.info
        return bool(list(info.peers_zid()) or list(info.routers_zid()))

    def wait_linked(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a first link; True once there is one."""
        deadline = time.monotonic() + timeout
        while not self.linked():
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)
        return True

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def publish(self, key: str, payload: bytes) -> None:
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self.session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE
                )
                self._publishers[key] = pub
        pub.put(payload)

    def subscribe(self, key_expr: str, callback: Callback) -> Closeable:
        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        def declare() -> object:
            return self.session.declare_subscriber(key_expr, on_sample)

        return self._keep(_Closer(declare))

    def declare_token(self, key: str) -> Closeable:
        def declare() -> object:
            return self.session.liveliness().declare_token(key)

        return self._keep(_Closer(declare))

    def watch_tokens(self, key_expr: str, callback: LivenessCallback) -> Closeable:
        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        def declare() -> object:
            return self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)

        return self._keep(_Closer(declare))

    def _drop_publishers(self) -> None:
        """Undeclare the cached publishers (the caller holds the lock)."""
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except Exception:
                pass  # the session may already be closed
        self._publishers.clear()

    def _keep(self, h: _Closer) -> _Closer:
        """Remember h to close with the session; forget the handles closed meanwhile (a robot re-subscribes while alone)."""
        with self._lock:
            self._handles = [o for o in self._handles if not o.closed]
            self._handles.append(h)
        return h

    def close(self) -> None:
        with self._lock:
            handles, self._handles = self._handles, []
        for h in handles:
            h.close()
        with self._lock:
            self._drop_publishers()
        if not self.session.is_closed():
            self.session.close()
