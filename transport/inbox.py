"""A thread-safe inbox: bus callbacks push, the owner's loop pops with a timeout."""

from __future__ import annotations

import queue
import threading
import time
from collections import Counter
from typing import Any

__all__ = ["Inbox", "Drops", "LIMIT"]


class Drops(Counter[str]):
    """Messages dropped, counted by reason ("late", "duplicate", "malformed:garbage", ...)."""


#: Bytes an inbox holds before it drops what arrives: far more than a run queues (a
#: coordinator holds a step's states, a robot its team's; a flood of 600 states at the
#: vertex limit is 216 MB), little enough that a sender flooding the key space cannot
#: grow a process without bound.
LIMIT = 256 * 2**20
_ITEM = 100  # bytes counted per item besides its payload (a token's payload is a flag)


class Inbox:
    """``limit``: bytes of payload held before new items are dropped, counted in ``overflow``
    and, given ``drops``, as ``drops["inbox_full"]`` (the owner reports its drops); None: no limit."""

    def __init__(self, limit: int | None = LIMIT, drops: Drops | None = None) -> None:
        # SimpleQueue: put and get in C, without the Condition of queue.Queue (every
        # message of every process passes through one of these).
        self._q: queue.SimpleQueue[tuple[str, Any, int]] = queue.SimpleQueue()  # kind, item, bytes counted
        self.limit = limit
        self.held = 0  # bytes queued (counted only with a limit)
        self.overflow = 0  # items dropped because the inbox was full
        self._drops = drops
        self._lock = threading.Lock()  # callbacks run on several bus threads

    def put(self, kind: str, item: Any) -> None:
        if self.limit is None:
            self._q.put((kind, item, 0))  # nothing to count: no lock on the recorder's path
            return
        size = _size(item)
        with self._lock:
            if self.held + size > self.limit:
                self.overflow += 1
                if self._drops is not None:
                    self._drops["inbox_full"] += 1
                return
            self.held += size
        self._q.put((kind, item, size))

    def callback(self, kind: str) -> Any:
        """A bus callback pushing (kind, (key, payload)) for every sample."""
        put = self.put
        return lambda key, payload: put(kind, (key, payload))

    def get(self, timeout: float) -> tuple[str, Any] | None:
        """Next item, or None after ``timeout`` seconds.

        Waits in short slices: a signal delivered to another thread (SIGINT to the
        process group lands on any thread) is then acted on within 0.2 s.
        """
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            try:
                got = self._q.get(timeout=max(0.0, min(0.2, deadline - time.monotonic())))
            except queue.Empty:
                if time.monotonic() >= deadline:
                    return None
                continue
            kind, item, size = got
            if size:
                with self._lock:
                    self.held -= size
            return kind, item


def _size(item: Any) -> int:
    """Bytes an item is counted as: ``_ITEM``, plus its payload's length if the item is a
    (key, payload, ...) tuple whose payload is bytes (decoded messages and flags count ``_ITEM``)."""
    payload = item[1] if isinstance(item, tuple) and len(item) >= 2 else None
    return _ITEM + (len(payload) if isinstance(payload, (bytes, bytearray, memoryview)) else 0)
