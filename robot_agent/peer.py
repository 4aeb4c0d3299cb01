"""The robot process loop of a distributed run: sense, hear the neighbours, decide, move.

No coordinator is in the loop. Each step a robot publishes its state, waits
only for its neighbours (the robots of the team it last heard within the
communication radius), and decides its move itself with a
:class:`DistributedPlanner`; it publishes that decision, with the neighbour
states it used, and moves. Rules of the wait:

- lockstep (``lockstep=True``): every live robot's state of this very step, so
  the run is deterministic and ``swarm sim --distributed`` reproduces it;
- otherwise, bounded lag: every live neighbour's newest state must be at most
  one step behind; the freshest of each is used. Robots step at their own pace,
  at most a step apart from the neighbours they wait for.

A neighbour whose liveliness token is gone is not waited for; one that is
alive but silent for ``max_age`` seconds, or five of the team's step periods
if that is longer (frozen, cut off), is aged out and not waited for until it
is heard again. Either way the others go on. A state newer than any heard
before its token went counts as the token back: over a healed link Zenoh does
not always announce again a token it withdrew (a robot cut off for 3 s once
heard none of the others' tokens for the rest of the run, and went on alone
beside them). A robot that hears no neighbour's state at all for a while
(``listen_again`` seconds, or two age bounds if longer) opens a new Zenoh
session (``ZenohBus.reopen``) once its session has had a link for a second
(over any other bus it declares its subscriptions again); the waits double up
to 16 times while the silence lasts. Over a
healed client link a robot once heard no state for the rest of the run, its own
states still reaching the others and the router still answering its liveliness
queries, and declaring its subscriptions again on the same session (9 times)
did not help.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from robot_agent.core import RobotCore
from robot_agent.distributed import DistributedPlanner, used_of
from swarm.domain.clock import Clock, SystemClock
from swarm.domain.errors import ProtocolError
from transport import keys
from transport.bus import Bus, Closeable, Reopenable
from transport.inbox import Drops, Inbox
from transport.messages import Decision, Event, RobotState, Targets
from transport.presence import wait_for_departure, wait_for_roles

__all__ = ["PeerAgent", "MAX_AGE"]

MAX_AGE = 1.0  # seconds a live neighbour may stay silent before it is no longer waited for
_KEEP = 4  # states kept per neighbour (lockstep needs this step's; others may be a step ahead)
_PACE_WINDOW = 50  # steps whose median period a robot alone keeps to
_AGE_PERIODS = 5  # a silent neighbour is waited for at least this many of the team's step periods
LISTEN_AGAIN = 2.0  # seconds with no neighbour heard before a new session is opened (or the subscriptions declared again)
_LINK_GRACE = 1.0  # seconds a silent robot's session has its link back before a new one is opened
_SETTLE = 0.1  # seconds per round a robot that fell behind takes in the messages queued while it was away
_SETTLE_ROUNDS = 10  # such rounds at most
_REOPEN_BACKOFF = 16  # a silence that goes on is met by a new session after 2, 4, ... up to 16 such waits


class PeerAgent:
    """One robot of a distributed run (see the module docstring)."""

    def __init__(
        self,
        core: RobotCore,
        planner: DistributedPlanner,
        bus: Bus,
        *,
        run: str,
        team: Sequence[str],
        iterations: int,
        lockstep: bool = False,
        comm_radius: float = math.inf,
        max_age: float = MAX_AGE,
        wait_for: Sequence[str] = ("recorder",),
        startup_timeout: float = 60.0,
        join: bool = False,
        linger: float = 5.0,
        listen_again: float = LISTEN_AGAIN,
        clock: Clock | None = None,
    ) -> None:
        self.core = core
        self.planner = planner
        self.bus = bus
        self.run_id = run
        self.id = core.robot_id
        self.team = tuple(t for t in team if t != self.id)
        self.iterations = iterations
        self.lockstep = lockstep
        self.comm_radius = comm_radius
        self.max_age = max_age
        self.wait_for = tuple(wait_for)
        self.startup_timeout = startup_timeout
        self.join = join
        self.linger = linger
        self.listen_again = listen_again
        self.clock = clock or SystemClock()
        self.drops = Drops()
        self.inbox = Inbox(drops=self.drops)
        self.steps_done = 0
        self._last_move: float | None = None  # monotonic time of the last move
        self._heard: dict[str, dict[int, RobotState]] = {}  # newest states per neighbour, by step
        self._heard_at: dict[str, float] = {}  # monotonic time of each neighbour's newest state
        self._alive: set[str] = set()
        self._gone_at: dict[str, int] = {}  # newest step heard of a neighbour when its token went
        self._aged: set[str] = set()  # silent past max_age: not waited for until heard again
        self._periods: list[float] = []  # recent step periods with neighbours heard, seconds (the team's pace)
        self._subs: list[Closeable] = []
        self._heard_any = time.monotonic()  # monotonic time of the newest state heard from any neighbour, of the start, or of the last listen
        self._relistened = 0  # times the subscriptions were declared again in the present silence
        self._linked_since: float | None = None  # in a silence, since when the session has had a link

    def _event(self, kind: str, step: int = -1, detail: str = "") -> None:
        ev = Event(kind=kind, source=self.id, robot_id=self.id, step=step, detail=detail, t_ns=self.clock.now_ns())
        self.bus.publish(keys.event(self.run_id, self.id), ev.to_msgpack())

    def run(self) -> int:
        """Run the steps to the scenario's last; returns the number of moves made."""
        self._listen()
        token = self.bus.declare_token(keys.alive(self.run_id, "robot", self.id))
        try:
            wait_for_roles(self.bus, self.run_id, self.wait_for, self.startup_timeout, who=f"robot {self.id}")
            k = self._start()
            self._heard_any = time.monotonic()  # the start-up wait is no silence
            self._event("joined" if self.join else "ready", step=k, detail=f"distributed, {'lockstep' if self.lockstep else 'bounded lag 1'}, from step {k}")
            while k < self.iterations:
                k = self._catch_up(k)
                own = self.core.sense(k)
                self.bus.publish(keys.robot_state(self.run_id, self.id), own.to_msgpack())
                if k + 1 >= self.iterations:
                    break  # the last step is sensed for the final J, not acted on
                self._check_hearing(k)
                neighbours = self._gather(k, own)
                target, J = self.planner.plan(k, own, neighbours)
                decision = Decision(self.id, k, (float(target[0]), float(target[1])), J, used_of(neighbours), self.planner.lag, self.clock.now_ns())
                self.bus.publish(keys.decision(self.run_id, self.id), decision.to_msgpack())
                self.core.act(Targets(step=k, robot_ids=(self.id,), targets=np.asarray(target, dtype=float)[None], J=J))
                self._pace(alone=not neighbours)
                self.steps_done += 1
                self._last_move = time.monotonic()
                k += 1
            self._event("done", step=self.iterations - 1, detail=f"{self.steps_done} steps, {self.core.distance:.3f} m driven")
            if "recorder" in self.wait_for:
                wait_for_departure(self.bus, self.run_id, "recorder", self.linger)
            return self.steps_done
        finally:
            for s in self._subs:
                s.close()
            token.close()

    def _listen(self) -> None:
        """Declare the subscriptions to the team's states and liveliness tokens (again: then the old ones are closed after).

        New before old, so nothing is missed in between; a state heard on both is dropped as a duplicate.
        """
        old, self._subs = self._subs, [
            self.bus.subscribe(keys.robot_states(self.run_id), self.inbox.callback("state")),
            self.bus.watch_tokens(keys.alive(self.run_id, "robot") + "/*", self.inbox.callback("alive")),
        ]
        for s in old:
            s.close()

    def _check_hearing(self, k: int) -> None:
        """After a silence from every neighbour, listen again (module docstring); a no-op for a team of one.

        On a bus that can open a new session and tell whether it has a link
        (:class:`~transport.bus.Reopenable`), that is what it does, once it has had a link for a
        second (the old session may still come back by itself); on any other bus
        it declares its subscriptions again.
        """
        if not self.team:
            return
        now = time.monotonic()
        quiet = max(self.listen_again, 2 * self.age_bound()) * min(2**self._relistened, _REOPEN_BACKOFF)
        if now - self._heard_any <= quiet:
            return
        how = "subscriptions declared again"
        if isinstance(self.bus, Reopenable):
            if not self.bus.linked():
                self._linked_since = None
                return  # cut off: nothing to do until the link is back
            if self._linked_since is None:
                self._linked_since = now
            if now - self._linked_since < _LINK_GRACE:
                return
            if self.bus.reopen():
                how = "Zenoh session opened again"
            else:
                self._listen()
        else:
            self._listen()
        if self._relistened < 2:  # said twice per silence at most: alone for good (the others gone), it would say it every few seconds
            self._event("waiting", step=k, detail=f"heard no neighbour for {now - self._heard_any:.1f} s: {how}")
        self._heard_any = time.monotonic()
        self._linked_since = None
        self._relistened += 1

    def _start(self) -> int:
        """The first step: 0 once the team's robots are up (or the start-up wait ends); joining, the team's newest step."""
        deadline = time.monotonic() + self.startup_timeout
        while time.monotonic() < deadline:
            if self.join and self._heard:
                return max(max(steps) for steps in self._heard.values())
            if not self.join and self._alive >= set(self.team):
                return 0
            item = self.inbox.get(min(0.2, deadline - time.monotonic()))
            if item is not None:
                self._take(item)
        return 0  # nobody to join, or robots not up by now: they are heard when they come

    def _pace(self, *, alone: bool) -> None:
        """Alone, keep the pace the team had; with neighbours, their states set it.

        A robot that hears no one (cut off, or the others gone) would otherwise
        step as fast as the CPU goes and leave the team's step count behind; its
        neighbours, once they hear it again, would have to skip ahead to it.
        """
        now = time.monotonic()
        last = self._last_move
        if last is None:
            return
        if not alone:
            self._periods.append(now - last)
            del self._periods[:-_PACE_WINDOW]
        elif self._periods:
            time.sleep(max(0.0, self._period() - (now - last)))

    def _catch_up(self, k: int) -> int:
        """The step to take next: k, or the live neighbours' newest if they are further ahead than the lag allows.

        Only a robot that was frozen or cut off for a while finds itself behind
        (its neighbours aged it out and went on); it rejoins the team's pace at
        once instead of making them wait while it replays the steps it missed.
        """
        self._drain(0.0)
        ahead = self._newest(k)
        if self.lockstep or ahead <= k + 1:
            return k
        # Woken from a freeze, the messages queued meanwhile still arrive for a
        # while (once the first drain saw the team at 113 and the rest at 202: two
        # skips, the first on stale states). Take them in until the team's step
        # grows no faster than its pace.
        period = self._period() if self._periods else _SETTLE
        for _ in range(_SETTLE_ROUNDS):
            self._drain(_SETTLE)
            before, ahead = ahead, self._newest(k)
            if ahead - before <= 2 + _SETTLE / max(period, 1e-3):
                break
        self._event("stale", step=ahead, detail=f"fell behind: skipped steps {k}-{ahead - 1}, to the team's step {ahead}")
        self.drops["steps_skipped"] += ahead - k
        return min(ahead, self.iterations - 1)

    def _drain(self, seconds: float) -> None:
        """Take in what the inbox holds, and what arrives within ``seconds``."""
        deadline = time.monotonic() + seconds
        while (item := self.inbox.get(max(0.0, deadline - time.monotonic()))) is not None:
            self._take(item)

    def _period(self) -> float:
        """The median of the recent step periods with neighbours heard (the team's pace); only when there are some."""
        return sorted(self._periods)[len(self._periods) // 2]

    def _newest(self, k: int) -> int:
        """The newest step heard of a live neighbour (k if none)."""
        return max((max(self._heard[rid]) for rid in self._alive if self._heard.get(rid)), default=k)

    def _take(self, item: tuple[str, Any]) -> None:
        kind, value = item
        if kind == "alive":
            key, up = value
            parsed = keys.parse_alive(key)
            if parsed is not None and parsed[0] == "robot" and parsed[1] and parsed[1] != self.id:
                who = parsed[1]
                if up:
                    self._alive.add(who)
                    self._gone_at.pop(who, None)
                else:
                    self._alive.discard(who)
                    self._gone_at[who] = max(self._heard.get(who, ()), default=-1)
            return
        key, payload = value
        rid = keys.parse_robot_state(key)
        if rid is None or rid == self.id:
            return
        try:
            st = RobotState.from_msgpack(payload)
        except ProtocolError as exc:
            self.drops[f"malformed:{exc.reason}"] += 1
            return
        if st.robot_id != rid:
            self.drops["spoofed_key"] += 1
            return
        if rid not in self.team:
            self.drops["not_in_team"] += 1
            return
        steps = self._heard.setdefault(rid, {})
        if st.step in steps:
            self.drops["duplicate"] += 1
            return
        steps[st.step] = st
        if rid in self._gone_at and st.step > self._gone_at[rid]:
            self._alive.add(rid)  # heard after its token went: back, announced or not (module docstring)
            del self._gone_at[rid]
        while len(steps) > _KEEP:
            del steps[min(steps)]
        self._heard_at[rid] = self._heard_any = time.monotonic()
        self._relistened = 0
        self._linked_since = None  # the silence is over: the next one waits out its own grace
        self._aged.discard(rid)

    def _near(self, rid: str, own: RobotState, k: int) -> bool:
        """Whether ``rid`` may be within the communication radius by the states of step k (unknown: yes)."""
        if math.isinf(self.comm_radius):
            return True
        steps = self._heard.get(rid)
        if not steps:
            return True
        st = steps[max(steps)]
        slack = self.planner.mission.max_step * (2 + max(0, k - st.step))  # how far it and we may have come since
        return math.hypot(st.pose[0] - own.pose[0], st.pose[1] - own.pose[1]) <= self.comm_radius + slack

    def _ready(self, rid: str, k: int) -> bool:
        steps = self._heard.get(rid, {})
        if self.lockstep:
            return k in steps
        return bool(steps) and max(steps) >= k - 1

    def age_bound(self) -> float:
        """Seconds a live neighbour may stay silent: ``max_age``, or a few of the team's step periods if longer.

        On a loaded machine (128 robots on 2 cores) a step takes about a second:
        a fixed bound would age out everyone all the time, and the lag between
        neighbours would no longer be bounded.
        """
        if not self._periods:
            return self.max_age
        return max(self.max_age, _AGE_PERIODS * self._period())

    def _gather(self, k: int, own: RobotState) -> dict[str, RobotState]:
        """The neighbour states to decide step k from, after waiting as the module docstring says."""
        max_age = self.age_bound()
        while True:
            now = time.monotonic()
            for rid in self._alive - self._aged:
                if now - self._heard_at.get(rid, now) > max_age:
                    self._aged.add(rid)
                    self.drops["aged_out"] += 1
            awaited = [rid for rid in self.team if rid in self._alive and rid not in self._aged and not self._ready(rid, k) and self._near(rid, own, k)]
            if not awaited:
                break
            oldest = min(self._heard_at.get(rid, now) for rid in awaited)
            item = self.inbox.get(max(0.0, oldest + max_age - now) + 0.001)
            if item is None:
                for rid in awaited:  # never heard at all: its first silence starts now
                    self._heard_at.setdefault(rid, time.monotonic())
                continue
            self._take(item)
        self._drain(0.0)  # whatever else arrived meanwhile: the freshest counts
        now = time.monotonic()
        chosen: dict[str, RobotState] = {}
        for rid, steps in self._heard.items():
            if self.lockstep:
                if k in steps:
                    chosen[rid] = steps[k]
            elif rid in self._alive and (now - self._heard_at[rid] <= max_age or max(steps) >= k - 1):  # gone: not watching any more
                chosen[rid] = steps[max(steps)]
        return {rid: st for rid, st in chosen.items() if math.hypot(st.pose[0] - own.pose[0], st.pose[1] - own.pose[1]) <= self.comm_radius}
