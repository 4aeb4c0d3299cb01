"""The monitor of a distributed run: the team's J at every step, for the log; it decides nothing.

It hears the robots' states and publishes, per step, the coverage of the
union of that step's polygons (:class:`Coverage`, in team order) on
``swarm/<run>/coordinator/coverage``. No robot listens to it: if it dies the
robots go on, and the J it did not publish can be computed from the recorded
states afterwards (the summary does).

A step is complete once every live robot that has not finished has reported
it (a robot that said "done" may still have states on the way), or once a
robot has reported a step five later (one that missed it was aged out by its
neighbours too). A stalled machine stalls it, never makes it
publish a step short of a robot: in lockstep its J is ``swarm sim``'s. The run is over
at its last step, or once every robot is gone; the monitor then says "done"
as the coordinator of a centralized run does, so the recorder and the
launcher know it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from typing import Any

from swarm.domain.clock import Clock, SystemClock
from swarm.domain.errors import ProtocolError
from swarm.domain.geometry import coverage
from swarm.domain.scenario import Mission
from transport import keys
from transport.bus import Bus
from transport.inbox import Drops, Inbox
from transport.messages import Coverage, Event, RobotState
from transport.presence import wait_for_departure, wait_for_roles

__all__ = ["MonitorNode"]

# Neighbours stay within a step of each other, so a robot this many steps ahead of step k
# means k is over: whoever has not reported it by then was aged out (frozen, cut off).
_AHEAD = 5


class MonitorNode:
    def __init__(
        self,
        mission: Mission,
        bus: Bus,
        *,
        run: str,
        wait_for: Sequence[str] = (),
        startup_timeout: float = 60.0,
        clock: Clock | None = None,
        say: Callable[[str], None] | None = None,
        say_every: float = 5.0,
    ) -> None:
        self.mission = mission
        self.bus = bus
        self.run_id = run
        self.wait_for = tuple(wait_for)
        self.startup_timeout = startup_timeout
        self.clock = clock or SystemClock()
        self.say = say
        self.say_every = say_every
        self.ids = tuple(r.id for r in mission.robots)
        self.iterations = mission.optimizer.iterations
        self.drops = Drops()
        self.inbox = Inbox(drops=self.drops)
        self.J: list[float] = []
        self._pending: dict[int, dict[str, RobotState]] = {}
        self._newest: dict[str, int] = {}
        self._furthest = -1  # the newest step any robot reported
        self._alive: set[str] = set()
        self._seen: set[str] = set()  # robots ever alive
        self.next_step = 0

    def _event(self, kind: str, step: int = -1, detail: str = "") -> None:
        ev = Event(kind=kind, source="coordinator", step=step, detail=detail, t_ns=self.clock.now_ns())
        self.bus.publish(keys.event(self.run_id, "coordinator"), ev.to_msgpack())

    def run(self) -> list[float]:
        """Follow the run to its end; returns the J published, one per step."""
        subs = [
            self.bus.subscribe(keys.robot_states(self.run_id), self.inbox.callback("state")),
            self.bus.watch_tokens(keys.alive(self.run_id, "robot") + "/*", self.inbox.callback("alive")),
        ]
        token = self.bus.declare_token(keys.alive(self.run_id, "coordinator"))
        try:
            wait_for_roles(self.bus, self.run_id, self.wait_for, self.startup_timeout, who="monitor")
            self._event("ready", detail=f"monitoring a distributed team of {len(self.ids)}")
            deadline = time.monotonic() + self.startup_timeout
            while not self._seen and time.monotonic() < deadline:
                if (item := self.inbox.get(0.2)) is not None:
                    self._take(item)
            next_say = time.monotonic() + self.say_every
            while self.next_step < self.iterations:
                item = self.inbox.get(0.2)
                if item is not None:
                    self._take(item)
                while self.next_step < self.iterations:
                    if self._complete(self.next_step):
                        self._publish(self.next_step)
                    elif self._unheard(self.next_step):
                        self.drops["step_unheard"] += 1  # no state of it reached us (we started late, a cut): skip it
                        self.next_step += 1
                    else:
                        break
                if self._seen and not self._alive:  # every robot is gone: what is in hand is all there is
                    for k in sorted(self._pending):
                        self._publish(k)
                    break
                if self.say and time.monotonic() >= next_say:
                    J = f"  J={self.J[-1]:.4f}" if self.J else ""
                    self.say(f"monitor: step {self.next_step}/{self.iterations}{J}  robots alive {len(self._alive)}/{len(self.ids)}")
                    next_say = time.monotonic() + self.say_every
            self._event("done", step=self.next_step - 1, detail=json.dumps({"dropped": dict(sorted(self.drops.items())), "distributed": True}))
            if "recorder" in self.wait_for:
                wait_for_departure(self.bus, self.run_id, "recorder", 5.0)
            return self.J
        finally:
            for s in subs:
                s.close()
            token.close()

    def _complete(self, k: int) -> bool:
        """Every robot still up has reported step k, or one is so far ahead that k is over.

        A robot's "done" may overtake its last states (another key), so done is
        not a reason to stop waiting for it; only its token gone is.
        """
        have = self._pending.get(k, {})
        if not have:
            return False
        if self._furthest >= k + _AHEAD:
            return True
        waiting = [rid for rid in self._alive if rid not in have and self._newest.get(rid, k) <= k]
        return not waiting

    def _unheard(self, k: int) -> bool:
        """Step k has no state and never will: a robot has reported a step two later."""
        if self._pending.get(k) or not self._pending:
            return False
        return self._furthest >= k + _AHEAD

    def _publish(self, k: int) -> None:
        have = self._pending.pop(k)
        team = tuple(rid for rid in self.ids if rid in have)
        J = coverage([have[rid].polygon for rid in team], self.mission.free_area, [have[rid].pose for rid in team])
        self.J.append(J)
        msg = Coverage(step=k, robot_ids=team, J=J, final=k + 1 >= self.iterations, t_ns=self.clock.now_ns())
        self.bus.publish(keys.coverage(self.run_id), msg.to_msgpack())
        if self.say and not self.next_step:
            self.say(f"monitor: the team is stepping (step {k}: J={J:.4f}, {len(team)} robots)")
        self.next_step = k + 1

    def _take(self, item: tuple[str, Any]) -> None:
        kind, value = item
        if kind == "alive":
            key, up = value
            parsed = keys.parse_alive(key)
            if parsed is not None and parsed[0] == "robot" and parsed[1] in self.ids:
                (self._alive.add if up else self._alive.discard)(parsed[1])
                self._seen.add(parsed[1])
            return
        key, payload = value
        rid = keys.parse_robot_state(key)
        try:
            st = RobotState.from_msgpack(payload)
        except ProtocolError as exc:
            self.drops[f"malformed:{exc.reason}"] += 1
            return
        if rid != st.robot_id or rid not in self.ids:
            self.drops["spoofed_key" if rid != st.robot_id else "not_in_team"] += 1
            return
        if st.step < self.next_step:
            self.drops["late"] += 1
            return
        if st.step >= self.iterations:
            self.drops["beyond_the_run"] += 1
            return
        step = self._pending.setdefault(st.step, {})
        if rid in step:
            self.drops["duplicate"] += 1
            return
        step[rid] = st
        self._newest[rid] = max(self._newest.get(rid, -1), st.step)
        self._furthest = max(self._furthest, st.step)
