"""A thread-safe inbox: bus callbacks push, the owner's loop pops with a timeout."""

from __future__ import annotations

import queue
import time
from collections import Counter
from typing import Any

__all__ = ["Inbox", "Drops"]


class Drops(Counter[str]):
    """Messages dropped, counted by reason ("late", "duplicate", "malformed:garbage", ...)."""


class Inbox:
    def __init__(self) -> None:
        # SimpleQueue: put and get in C, without the Condition of queue.Queue (every
        # message of every process passes through one of these).
        self._q: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()

    def put(self, kind: str, item: Any) -> None:
        self._q.put((kind, item))

    def callback(self, kind: str) -> Any:
        """A bus callback pushing (kind, (key, payload)) for every sample."""
        put = self._q.put
        return lambda key, payload: put((kind, (key, payload)))

    def get(self, timeout: float) -> tuple[str, Any] | None:
        """Next item, or None after ``timeout`` seconds.

        Waits in short slices: a signal delivered to another thread (SIGINT to the
        process group lands on any thread) is then acted on within 0.2 s.
        """
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            try:
                return self._q.get(timeout=max(0.0, min(0.2, deadline - time.monotonic())))
            except queue.Empty:
                if time.monotonic() >= deadline:
                    return None
