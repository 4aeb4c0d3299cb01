"""Readiness by presence: wait until the peers a process must reach are visible."""

from __future__ import annotations

import time
from collections.abc import Sequence

from swarm.domain.errors import SwarmError
from transport import keys
from transport.bus import Bus
from transport.inbox import Inbox

__all__ = ["wait_for_roles", "wait_for_departure"]


def wait_for_roles(bus: Bus, run: str, roles: Sequence[str], timeout: float, *, who: str) -> None:
    """Block until a liveliness token of every role in ``roles`` is seen.

    Seeing a peer's token means the mesh link to it is up and its
    subscriptions (declared before the token) are known: a message published
    after this returns reaches it. That is the readiness handshake.
    """
    if not roles:
        return
    inbox = Inbox()
    handle = bus.watch_tokens(keys.alive_all(run), lambda key, up: inbox.put("token", (key, up)))
    try:
        missing = set(roles)
        deadline = time.monotonic() + timeout
        while missing:
            item = inbox.get(deadline - time.monotonic())
            if item is None:
                raise SwarmError(f"{who}: no {', '.join(sorted(missing))} seen on run {run!r} within {timeout:g} s")
            key, up = item[1]
            parsed = keys.parse_alive(key)
            if up and parsed is not None:
                missing.discard(parsed[0])
    finally:
        handle.close()


def wait_for_departure(bus: Bus, run: str, role: str, timeout: float) -> bool:
    """Block until no liveliness token of ``role`` is left (or ``timeout``); True if it left.

    A process that published its last message waits for the recorder to leave:
    the recorder leaves only once it has written everyone's "done", so nothing
    still queued in this session is lost by closing it too early.
    """
    inbox = Inbox()
    present: set[str] = set()
    handle = bus.watch_tokens(keys.alive_all(run), lambda key, up: inbox.put("token", (key, up)))
    try:
        deadline = time.monotonic() + timeout
        settle = time.monotonic() + 0.05  # existing tokens arrive first (history)
        while True:
            now = time.monotonic()
            if now >= settle and not present:
                return True
            if now >= deadline:
                return False
            item = inbox.get(min(deadline, max(settle, now + 0.01)) - now)
            if item is None:
                continue
            key, up = item[1]
            parsed = keys.parse_alive(key)
            if parsed is not None and parsed[0] == role:
                (present.add if up else present.discard)(key)
    finally:
        handle.close()
