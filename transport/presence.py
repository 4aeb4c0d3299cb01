"""Readiness by presence: wait until the peers a process must reach are visible."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence

from swarm.domain.errors import SwarmError
from transport import keys
from transport.bus import Bus
from transport.inbox import Inbox

__all__ = ["wait_for_roles", "wait_for_departure"]


def wait_for_roles(
    bus: Bus, run: str, roles: Sequence[str], timeout: float, *, who: str, say: Callable[[str], None] | None = None, every: float = 5.0
) -> None:
    """Block until a liveliness token of every role in ``roles`` is seen.

    Seeing a peer's token means the mesh link to it is up and its
    subscriptions (declared before the token) are known: a message published
    after this returns reaches it. That is the readiness handshake.
    ``say`` (default: a line on stderr) is told every ``every`` seconds what
    is still awaited, so a process waiting for a missing peer is never silent.
    """
    if not roles:
        return
    say = say or (lambda line: print(line, file=sys.stderr, flush=True))
    inbox = Inbox()
    handle = bus.watch_tokens(keys.alive_all(run), lambda key, up: inbox.put("token", (key, up)))
    try:
        missing = set(roles)
        start = time.monotonic()
        deadline = start + timeout
        next_say = start + every
        while missing:
            now = time.monotonic()
            if now >= next_say:
                seen = len(set(roles)) - len(missing)
                say(f"{who}: waiting for {', '.join(sorted(missing))} on run {run!r} ({seen}/{len(set(roles))} seen, {now - start:.0f} s of {timeout:g} s)")
                next_say += every
            item = inbox.get(max(0.0, min(deadline, next_say) - now))
            if item is None:
                if time.monotonic() < deadline:
                    continue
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
