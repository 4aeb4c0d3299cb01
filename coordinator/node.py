"""The coordinator process loop: gather step k from every robot, decide, broadcast.

Lockstep keyed by step number. States are validated on decode and filed under
their step; a state for a step already decided is late, a second state for
the same (robot, step) is a duplicate, a state from a robot outside the team
is unknown, a state more than ``STEPS_AHEAD`` steps beyond the step being
gathered is too far ahead: all are dropped and counted, never mixed into a
step. So at most ``STEPS_AHEAD + 1`` steps of states are held, one state per
robot each, whatever a sender publishes.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from coordinator.core import CoordinatorCore
from swarm.domain.clock import Clock, SystemClock
from swarm.domain.errors import ProtocolError, SwarmError
from transport import keys
from transport.bus import Bus
from transport.inbox import Drops, Inbox
from transport.messages import Event, RobotState
from transport.presence import wait_for_departure, wait_for_roles

__all__ = ["CoordinatorNode", "StepTimeout", "STEPS_AHEAD"]

# A genuine robot is at most one step ahead of the step being gathered (after a resume, when
# targets that reached the robots but not the recorder are decided again); a few more is slack.
STEPS_AHEAD = 4


class StepTimeout(SwarmError):
    """Some robots sent no state for a step within the step timeout."""


@dataclass
class _Stats:
    drops: Drops = field(default_factory=Drops)
    steps: int = 0


class CoordinatorNode:
    def __init__(
        self,
        core: CoordinatorCore,
        bus: Bus,
        *,
        run: str,
        wait_for: Sequence[str] = (),
        startup_timeout: float = 60.0,
        step_timeout: float = 30.0,
        clock: Clock | None = None,
        start_step: int = 0,
        preload: Mapping[str, RobotState] | None = None,
        last_targets: bytes | None = None,
        say: Callable[[str], None] | None = None,
        say_every: float = 5.0,
    ) -> None:
        self.say = say  # progress lines (start-up waits, steps), every ``say_every`` seconds; None: silent
        self.say_every = say_every
        self._next_say = 0.0
        self.core = core
        self.bus = bus
        self.run_id = run
        self.wait_for = tuple(wait_for)
        self.startup_timeout = startup_timeout
        self.step_timeout = step_timeout
        self.clock = clock or SystemClock()
        self.team = set(core.ids)
        self.stats = _Stats()
        self.inbox = Inbox(drops=self.stats.drops)
        self._states: dict[int, dict[str, RobotState]] = defaultdict(dict)
        self._ready: set[str] = set()
        self._alive: set[str] = set()  # robots whose liveliness token is seen
        self._decided = start_step - 1  # last step whose targets were published
        for rid, st in (preload or {}).items():  # resuming: states of start_step already recorded
            if rid in self.team and st.step == start_step:
                self._states[start_step][rid] = st
        self.start_step = start_step
        self.active: list[str] = list(core.ids)  # the team expected at the next step
        self._announced_lost: set[str] = set()
        self._published: dict[bytes, int] = {}  # our own targets, to tell them from spoofed ones
        self._last_targets = last_targets  # the newest targets, re-sent to a robot that missed them
        self._resent: set[str] = set()
        if last_targets is not None:
            self._published[last_targets] = start_step - 1

    def _event(self, kind: str, step: int = -1, detail: str = "", robot_id: str = "") -> None:
        ev = Event(kind=kind, source="coordinator", robot_id=robot_id, step=step, detail=detail, t_ns=self.clock.now_ns())
        self.bus.publish(keys.event(self.run_id, "coordinator"), ev.to_msgpack())

    def _file(self, kind: str, key: str, payload: bytes) -> None:
        """File one incoming message: a state under its step, a ready event, a token change."""
        if kind == "alive":
            parsed = keys.parse_alive(key)
            if parsed is not None and parsed[0] == "robot" and parsed[1] in self.team:
                rid = parsed[1]
                (self._alive.add if payload else self._alive.discard)(rid)
                if not payload and rid in self.active and rid not in self._announced_lost:
                    # Said at once, with the step in progress: the log shows when coverage dropped.
                    self._event("lost", step=self._decided + 1, robot_id=rid, detail="liveliness token gone")
                    self._announced_lost.add(rid)
            return
        if kind == "targets":
            # Targets on our key that we did not publish: someone is spoofing the coordinator.
            step = self._published.get(payload)
            if step is None:
                self.stats.drops["spoofed_targets"] += 1
            return
        if kind == "event":
            try:
                ev = Event.from_msgpack(payload)
            except ProtocolError as exc:
                self.stats.drops[f"malformed:{exc.reason}"] += 1
                return
            if ev.kind == "ready" and ev.source in self.team:
                self._ready.add(ev.source)
            return
        try:
            st = RobotState.from_msgpack(payload)
        except ProtocolError as exc:
            self.stats.drops[f"malformed:{exc.reason}"] += 1
            return
        if st.robot_id not in self.team or keys.parse_robot_state(key) != st.robot_id:
            self.stats.drops["unknown_robot" if st.robot_id not in self.team else "spoofed_key"] += 1
            return
        if st.step <= self._decided:
            self.stats.drops["late"] += 1
            if st.step == self._decided and self._last_targets is not None and st.robot_id not in self._resent:
                # It missed our last targets (lost with a coordinator that died while sending them):
                # send them again, the same bytes; robots that have them drop the copy.
                self._resent.add(st.robot_id)
                self.bus.publish(keys.targets(self.run_id), self._last_targets)
                self.stats.drops["resent_targets"] += 1
            return
        if st.step > self._decided + 1 + STEPS_AHEAD:
            self.stats.drops["too_far_ahead"] += 1  # buffering it would let a sender grow us without bound
            return
        if st.robot_id in self._states[st.step]:
            self.stats.drops["duplicate"] += 1
            return
        self._states[st.step][st.robot_id] = st

    def _gather(self, k: int) -> list[str]:
        """Wait for step k's states from every live member of the team; returns the step's team.

        A robot whose token vanished is lost; one that sent nothing within the
        step timeout is stale and the step goes on without it; a robot of the
        mission that is not in the team but sent a state for step k (it joined or
        came back) is admitted. All three are announced as events.
        """
        deadline = time.monotonic() + self.step_timeout
        while True:
            got = self._states[k]
            pending = [r for r in self.active if r not in got and r in self._alive]
            if not pending or not self._pump(deadline):
                break
        got = self._states[k]
        for r in self.active:
            if r not in got:
                if r in self._alive:
                    self._event("stale", step=k, robot_id=r, detail=f"no state within {self.step_timeout:g} s")
                elif r not in self._announced_lost:
                    self._event("lost", step=k, robot_id=r, detail="liveliness token gone")
                self._announced_lost.discard(r)
        for r in got:
            if r not in self.active:
                self._event("joined", step=k, robot_id=r, detail="admitted")
        team = [r.id for r in self.core.mission.robots if r.id in got]
        if not team:
            raise SwarmError(f"coordinator: no robot left at step {k}")
        self.active = team
        return team

    def _pump(self, deadline: float) -> bool:
        """Handle one inbox item; False once the deadline has passed."""
        item = self.inbox.get(deadline - time.monotonic())
        if item is None:
            return time.monotonic() < deadline
        kind, (key, payload) = item
        self._file(kind, key, payload)
        return True

    def run(self) -> list[float]:
        """Run every iteration; returns the J sequence."""
        subs = [
            self.bus.subscribe(keys.robot_states(self.run_id), self.inbox.callback("state")),
            self.bus.subscribe(keys.events(self.run_id), self.inbox.callback("event")),
            self.bus.subscribe(keys.targets(self.run_id), self.inbox.callback("targets")),
            self.bus.watch_tokens(keys.alive_all(self.run_id), self.inbox.callback("alive")),
        ]
        token = self.bus.declare_token(keys.alive(self.run_id, "coordinator"))
        try:
            wait_for_roles(self.bus, self.run_id, self.wait_for, self.startup_timeout, who="coordinator")
            # A robot's ready event is data and may overtake the declaration of its
            # targets subscriber; its liveliness token is declared after that
            # subscriber and travels in order with it. Seeing both means the
            # targets will reach it.
            start = time.monotonic()
            deadline = start + self.startup_timeout
            self._next_say = start + self.say_every
            while self.start_step == 0 and not (self._ready == self.team and self.team <= self._alive):
                if not self._pump(min(deadline, self._next_say) if self.say else deadline) and time.monotonic() >= deadline:
                    missing = ", ".join(sorted(self.team - (self._ready & self._alive)))
                    raise SwarmError(f"coordinator: robots {missing} not ready within {self.startup_timeout:g} s")
                if self.say and time.monotonic() >= self._next_say:
                    ready = self._ready & self._alive
                    missing = ", ".join(sorted(self.team - ready))
                    self.say(f"coordinator: waiting for {missing} ({len(ready)}/{len(self.team)} robots ready, {time.monotonic() - start:.0f} s of {self.startup_timeout:g} s)")
                    self._next_say += self.say_every
            while self.start_step > 0 and not set(self.active) <= self._alive:
                if not self._pump(deadline):
                    break  # resuming: go on with the robots that are still there
            self._event("ready", detail=f"team of {len(self.team)} ready")
            if self.say:
                self.say(f"coordinator: team of {len(self.team)} ready, stepping from step {self.start_step}")
            for k in range(self.start_step, self.core.iterations):
                team = self._gather(k)
                if self.core.set_team(team):
                    self._event("team", step=k, detail=",".join(team))
                targets = self.core.step(k, {r: self._states[k][r] for r in team}, t_ns=self.clock.now_ns())
                self._states.pop(k, None)
                self._decided = k
                data = targets.to_msgpack()
                self._published[data] = k
                self._last_targets, self._resent = data, set()
                if len(self._published) > 64:  # our own echo arrives within a few steps
                    self._published.pop(next(iter(self._published)))
                self.bus.publish(keys.targets(self.run_id), data)
                self.stats.steps = k + 1
                if self.say and time.monotonic() >= self._next_say:
                    self.say(f"coordinator: step {k + 1}/{self.core.iterations}  J={targets.J:.4f}  team {len(team)}/{len(self.team)}")
                    self._next_say = time.monotonic() + self.say_every
            # The detail is JSON so the summary can count drops by reason.
            self._event("done", step=self.core.iterations - 1, detail=json.dumps({"dropped": dict(sorted(self.stats.drops.items()))}))
            if "recorder" in self.wait_for:
                wait_for_departure(self.bus, self.run_id, "recorder", 5.0)
            return self.core.J
        except SwarmError as exc:
            self._event("error", step=self._decided + 1, detail=str(exc))
            raise
        finally:
            for s in subs:
                s.close()
            token.close()
