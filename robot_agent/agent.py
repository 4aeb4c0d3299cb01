"""The robot agent process loop: sense, publish, wait for the target, move, repeat.

Lockstep by step number: the agent publishes its RobotState for step k and
waits for the Targets of step k; targets for any other step are late or
replayed and are dropped and counted, never acted on. The agent holds a
liveliness token for as long as it runs.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from swarm.domain.feasibility import Feasibility
from robot_agent.core import RobotCore
from swarm.domain.clock import Clock, SystemClock
from swarm.domain.errors import ProtocolError
from transport import keys
from transport.bus import Bus
from transport.inbox import Drops, Inbox
from transport.presence import wait_for_departure, wait_for_roles
from transport.messages import Event, RobotState, Targets

__all__ = ["RobotAgent", "LocalPlanner"]


class LocalPlanner(Protocol):
    """The hook for distributed CAO: a robot choosing its own target from its neighbours.

    Called once per step with this robot's state and the states of the
    neighbours heard within the communication radius for the same step;
    returns this robot's next position ((2,) metres) or None to follow the
    coordinator's target instead.
    """

    def plan(self, step: int, own: RobotState, neighbours: dict[str, RobotState]) -> np.ndarray | None: ...


class RobotAgent:
    def __init__(
        self,
        core: RobotCore,
        bus: Bus,
        *,
        run: str,
        wait_for: Sequence[str] = ("coordinator",),
        startup_timeout: float = 60.0,
        planner: LocalPlanner | None = None,
        team: Sequence[str] = (),
        comm_radius: float = float("inf"),
        neighbour_timeout: float = 2.0,
        clock: Clock | None = None,
        linger: float = 5.0,
        resend_ready: float = 3.0,
        join: bool = False,
        radius: float = 0.15,
    ) -> None:
        self.core = core
        self.linger = linger  # at most this long waiting for the recorder to leave at the end
        self.resend_ready = resend_ready
        self.join = join  # joining a run in progress: wait for any targets first
        self.radius = radius  # body radius, for the robot's own safety check of its targets
        self.waiting = False  # no coordinator alive
        self._state_bytes = b""
        self.bus = bus
        self.run_id = run
        self.id = core.robot_id
        self.wait_for = tuple(wait_for)
        self.startup_timeout = startup_timeout
        self.planner = planner
        self.team = tuple(t for t in team if t != core.robot_id)
        self.comm_radius = comm_radius
        self.neighbour_timeout = neighbour_timeout
        self.clock = clock or SystemClock()
        self.drops = Drops()
        self.steps_done = 0
        self.inbox = Inbox(drops=self.drops)

    def _event(self, kind: str, step: int = -1, detail: str = "") -> None:
        ev = Event(kind=kind, source=self.id, robot_id=self.id, step=step, detail=detail, t_ns=self.clock.now_ns())
        self.bus.publish(keys.event(self.run_id, self.id), ev.to_msgpack())

    def run(self) -> int:
        """Run until the coordinator's final targets; returns the number of steps taken.

        Lockstep: publish the state for step k, wait for the targets of step k (or
        a later step, if this robot was left behind), act if this robot is in
        that step's team, then sense and publish step (targets.step + 1). A robot
        started with ``join`` waits for any targets to learn the current step.
        While no coordinator is alive it holds position and reports ``waiting``;
        when one appears it re-publishes its state so the new one can decide.
        """
        subs = [
            self.bus.subscribe(keys.targets(self.run_id), self.inbox.callback("targets")),
            self.bus.watch_tokens(keys.alive(self.run_id, "coordinator"), self.inbox.callback("coordinator")),
            self.bus.subscribe(keys.event(self.run_id, "coordinator"), self.inbox.callback("coordinator_event")),
        ]
        if self.planner is not None:
            subs.append(self.bus.subscribe(keys.robot_states(self.run_id), self.inbox.callback("state")))
        token = self.bus.declare_token(keys.alive(self.run_id, "robot", self.id))
        try:
            wait_for_roles(self.bus, self.run_id, self.wait_for, self.startup_timeout, who=f"robot {self.id}")
            self._event("joined" if self.join else "ready", detail=f"{len(self.wait_for)} peers seen")
            k: int | None = None if self.join else 0
            state = self._publish_state(0) if k == 0 else None
            while True:
                local = self._plan(k, state) if self.planner is not None and state is not None and k is not None else None
                targets = self._await_targets(k, state)
                if targets is None:  # the run ended without a final step for this robot
                    self._event("done", step=k if k is not None else -1, detail="the run ended before this robot was admitted")
                    return self.steps_done
                if state is not None and targets.step == k:
                    self.steps_done += 1
                    if not targets.final and self.id in targets.robot_ids:
                        self._act(targets, local, state)
                if targets.final:
                    self._event("done", step=targets.step, detail=f"{self.steps_done} steps, {self.core.distance:.3f} m driven")
                    if "recorder" in self.wait_for:
                        wait_for_departure(self.bus, self.run_id, "recorder", self.linger)
                    return self.steps_done
                k = targets.step + 1
                state = self._publish_state(k)
        finally:
            for s in subs:
                s.close()
            token.close()

    def _publish_state(self, k: int) -> RobotState:
        state = self.core.sense(k)
        self._state_bytes = state.to_msgpack()
        self.bus.publish(keys.robot_state(self.run_id, self.id), self._state_bytes)
        return state

    def _act(self, targets: Targets, local: np.ndarray | None, state: RobotState) -> None:
        """Move to this robot's target, unless it is not safe by the robot's own sensing.

        The coordinator's feasibility rule is re-checked here on the robot's own
        polygon (the same bytes the coordinator used, so genuine targets always
        pass): a spoofed or corrupted target cannot drive the robot into
        something it has not seen to be free.
        """
        target = np.asarray(local) if local is not None else targets.target_for(self.id)
        if target is None:
            return
        safe = Feasibility([state.polygon], self.radius)
        here = np.asarray(state.pose)
        if not np.array_equal(target, here) and not safe.robot_ok(0, np.asarray(target, dtype=float)[None])[0]:
            self.drops["unsafe_target"] += 1
            return
        self.core.act(Targets(step=targets.step, robot_ids=(self.id,), targets=np.asarray(target, dtype=float)[None], J=targets.J))

    def _await_targets(self, k: int | None, state: RobotState | None) -> Targets | None:
        first = k is None or k == 0
        resend = False  # a new coordinator appeared: repeat our state until it decides
        while True:
            item = self.inbox.get(self.resend_ready if first or resend else 3600.0)
            if item is None:
                if first and k == 0:
                    # A peer that joined the mesh late may have missed "ready" (repeats are ignored).
                    self._event("ready", detail="repeated: no targets yet")
                if resend:
                    # Its token can reach us before the link its subscriptions travel on:
                    # a state sent too early is lost, so repeat it (repeats are dropped and counted).
                    self.bus.publish(keys.robot_state(self.run_id, self.id), self._state_bytes)
                continue
            kind, (key, payload) = item
            if kind == "coordinator":
                if not payload:
                    self.waiting = True
                    self._event("waiting", step=k if k is not None else -1, detail="coordinator lost: holding position")
                elif self.waiting and state is not None:
                    self.waiting = False
                    resend = True
                    self.bus.publish(keys.robot_state(self.run_id, self.id), self._state_bytes)
                continue
            if kind == "coordinator_event":
                try:
                    ev = Event.from_msgpack(payload)
                except ProtocolError:
                    continue
                if ev.kind == "done" and ev.source == "coordinator":
                    return None  # a final step we took part in arrives as targets first
                continue
            if kind != "targets":
                continue  # neighbour states arriving after planning: not needed any more
            try:
                msg = Targets.from_msgpack(payload)
            except ProtocolError as exc:
                self.drops[f"malformed:{exc.reason}"] += 1
                continue
            if k is not None and msg.step < k:
                self.drops["late"] += 1
                continue
            if k is not None and msg.step > k:
                self.drops["left_behind"] += 1  # this robot missed step k: resynchronise
            return msg

    def _plan(self, k: int, own: RobotState) -> np.ndarray | None:
        """Gather the team's states for step k (bounded wait), keep those within comm radius, plan."""
        assert self.planner is not None
        heard: dict[str, RobotState] = {}
        deadline = time.monotonic() + self.neighbour_timeout
        held: list[tuple[str, object]] = []
        while time.monotonic() < deadline and len(heard) < len(self.team):
            item = self.inbox.get(deadline - time.monotonic())
            if item is None:
                break
            kind, (key, payload) = item
            if kind != "state":
                held.append(item)
                continue
            try:
                st = RobotState.from_msgpack(payload)
            except ProtocolError as exc:
                self.drops[f"malformed:{exc.reason}"] += 1
                continue
            if st.robot_id == self.id or st.step != k:
                continue
            heard[st.robot_id] = st
        for it in held:
            self.inbox.put(*it)
        neighbours = {
            rid: st for rid, st in heard.items() if np.hypot(st.pose[0] - own.pose[0], st.pose[1] - own.pose[1]) <= self.comm_radius
        }
        return self.planner.plan(k, own, neighbours)
