"""The bus seam: what agents, the coordinator and the recorder need from a transport.

:class:`ZenohBus` (``transport.zenoh_bus``) is the real one; :class:`MemoryBus`
is an in-process double for unit tests. Callbacks run on the transport's
threads: they must be quick (push onto a queue) and must not raise.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Protocol, runtime_checkable

__all__ = ["Bus", "Closeable", "MemoryBus", "Reopenable", "key_matches", "Callback", "LivenessCallback"]

Callback = Callable[[str, bytes], None]  # (key, payload)
LivenessCallback = Callable[[str, bool], None]  # (key, alive?)


class Closeable(Protocol):
    def close(self) -> None: ...


class Bus(Protocol):
    def publish(self, key: str, payload: bytes) -> None:
        """Send reliably (blocking under congestion, never dropped)."""

    def subscribe(self, key_expr: str, callback: Callback) -> Closeable: ...

    def declare_token(self, key: str) -> Closeable:
        """Hold a liveliness token at ``key`` until closed (or the process dies)."""
        ...

    def watch_tokens(self, key_expr: str, callback: LivenessCallback) -> Closeable:
        """Be told of tokens appearing (True) and vanishing (False), existing ones included."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class Reopenable(Protocol):
    """A bus that can tell whether its session has a link and open a new session (``ZenohBus``)."""

    def linked(self) -> bool:
        """Whether the session has a link to a router or peer now."""
        ...

    def reopen(self) -> bool:
        """Open a new session with every open subscription and token declared on it; False if it could not."""
        ...


def key_matches(expr: str, key: str) -> bool:
    """Zenoh key-expression matching for '*' (one chunk) and '**' (any chunks)."""
    e, k = expr.split("/"), key.split("/")

    def match(i: int, j: int) -> bool:
        if i == len(e):
            return j == len(k)
        if e[i] == "**":
            return any(match(i + 1, jj) for jj in range(j, len(k) + 1))
        if j == len(k):
            return False
        return (e[i] == "*" or e[i] == k[j]) and match(i + 1, j + 1)

    return match(0, 0)


class _Handle:
    def __init__(self, on_close: Callable[[], None]) -> None:
        self._on_close = on_close

    def close(self) -> None:
        self._on_close()


class MemoryBus:
    """A bus within one process: every MemoryBus made from the same hub sees the others.

    ``MemoryBus()`` makes a new hub; ``bus.peer()`` another endpoint on it.
    Delivery is synchronous, in publish order, on the publisher's thread.
    """

    def __init__(self, _hub: dict[str, object] | None = None) -> None:
        self._hub: dict[str, object] = _hub if _hub is not None else {"subs": [], "tokens": {}, "watch": [], "lock": threading.RLock()}
        self._mine: list[tuple[str, object]] = []
        self.closed = False

    def peer(self) -> MemoryBus:
        return MemoryBus(self._hub)

    @property
    def _lock(self) -> threading.RLock:
        return self._hub["lock"]  # type: ignore[return-value]

    def publish(self, key: str, payload: bytes) -> None:
        with self._lock:
            subs = list(self._hub["subs"])  # type: ignore[call-overload]
        for expr, cb in subs:
            if key_matches(expr, key):
                cb(key, bytes(payload))

    def subscribe(self, key_expr: str, callback: Callback) -> Closeable:
        entry = (key_expr, callback)
        with self._lock:
            self._hub["subs"].append(entry)  # type: ignore[attr-defined]
        return _Handle(lambda: self._remove("subs", entry))

    def _remove(self, where: str, entry: object) -> None:
        with self._lock:
            lst = self._hub[where]
            if entry in lst:  # type: ignore[operator]
                lst.remove(entry)  # type: ignore[attr-defined]

    def declare_token(self, key: str) -> Closeable:
        token = object()
        with self._lock:
            self._hub["tokens"][token] = key  # type: ignore[index]
            watchers = list(self._hub["watch"])  # type: ignore[call-overload]
        for expr, cb in watchers:
            if key_matches(expr, key):
                cb(key, True)

        def drop() -> None:
            with self._lock:
                gone = self._hub["tokens"].pop(token, None)  # type: ignore[attr-defined]
                watchers = list(self._hub["watch"])  # type: ignore[call-overload]
            if gone is not None:
                for expr, cb in watchers:
                    if key_matches(expr, gone):
                        cb(gone, False)

        self._mine.append(("token", drop))
        return _Handle(drop)

    def watch_tokens(self, key_expr: str, callback: LivenessCallback) -> Closeable:
        entry = (key_expr, callback)
        with self._lock:
            self._hub["watch"].append(entry)  # type: ignore[attr-defined]
            existing = list(self._hub["tokens"].values())  # type: ignore[attr-defined]
        for key in existing:
            if key_matches(key_expr, key):
                callback(key, True)
        return _Handle(lambda: self._remove("watch", entry))

    def close(self) -> None:
        for kind, drop in self._mine:
            if kind == "token":
                drop()  # type: ignore[operator]
        self._mine.clear()
        self.closed = True
