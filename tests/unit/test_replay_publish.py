"""Re-publishing a recording: what a receiver sees, and in which order."""

from pathlib import Path

import msgpack

from logs.reader import Recorded, Recording
from logs.replay import publish
from transport import keys
from transport.bus import MemoryBus
from transport.messages import Event


def _recording() -> Recording:
    up = msgpack.packb({"alive": True, "t_ns": 1})
    done = Event(kind="done", source="r1", t_ns=2).to_msgpack()
    return Recording(
        Path("run.mcap"),
        [
            Recorded(keys.alive("run", "robot", "r1"), "liveliness", 1, 1, 0, up),
            Recorded(keys.event("run", "r1"), "event", 2, 2, 1, done),
        ],
    )


def test_the_replayed_tokens_stay_declared_until_the_hold_returns_after_the_last_message():
    """A recorder stopping once every robot alive said "done" must get r1's "done" before r1's token goes."""
    bus = MemoryBus()
    seen: list[tuple[str, object]] = []
    watcher = bus.peer()
    watcher.watch_tokens(keys.alive_all("run"), lambda key, up: seen.append(("token", up)))
    watcher.subscribe(keys.run_space("run"), lambda key, payload: seen.append(("message", key)))

    publish(_recording(), bus, rate=0, hold=lambda: seen.append(("hold", None)))

    assert seen == [("token", True), ("message", keys.event("run", "r1")), ("hold", None), ("token", False)]


def test_without_a_hold_the_tokens_go_right_after_the_last_message():
    bus = MemoryBus()
    seen: list[object] = []
    bus.peer().watch_tokens(keys.alive_all("run"), lambda key, up: seen.append(up))
    assert publish(_recording(), bus, rate=0) == 1
    assert seen == [True, False]
