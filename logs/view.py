"""The viewer: a run as Foxglove messages, live from the bus, from a recording, or into a file.

:class:`ViewModel` is what a viewer knows of a run: it is fed the run's own
messages (robot states, targets, events, liveliness) and builds the JSON
messages of :mod:`logs.foxglove`. Three things drive it:

- :class:`LiveView` (``swarm view``, ``swarm run --view``) subscribes to a
  run's key space like the recorder. Bus callbacks only append to a bounded
  queue (the oldest sample is dropped, and counted, if the viewer falls
  behind), so a slow viewer never blocks a publisher; scenes are drawn for
  the newest step at most ``max_hz`` times a second, J and events for every
  step. The Foxglove server drops the oldest frames for a slow client.
- :class:`Playback` (``swarm replay --view``) feeds a recording at its recorded
  pace times ``rate``, with play, pause, speed and seek from the Foxglove app
  (its playback bar) or ``--seek STEP``.
- :func:`export_foxglove` (``swarm replay --export-foxglove``) writes every step
  to an MCAP file that Foxglove opens.

The map is drawn only when the viewer is given the scenario (the controller
never sees it); without it the viewer shows what the robots report, and says
so in the event log.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from foxglove.websocket import ServerListener

from logs import foxglove as fx
from logs.reader import Recorded, Recording
from logs.replay import scenario_of
from swarm.domain.clock import Clock, SystemClock
from swarm.domain.errors import LogError, ProtocolError
from swarm.domain.geometry import as_polygon
from swarm.domain.scenario import Scenario
from transport import keys
from transport.bus import Bus
from transport.messages import Coverage, Decision, Event, RobotState, Targets, decode

__all__ = ["ViewTeam", "ViewModel", "Sink", "MemorySink", "FoxgloveServer", "LiveView", "Playback", "export_foxglove", "QUEUE"]

QUEUE = 100_000  # samples waiting for the viewer; beyond this the oldest is dropped
_SHOWN = ("robot_state", "targets", "coverage", "decision", "event")  # recorded kinds the view uses
_MOVED = 0.1  # metres a robot moves before its polygon adds to the explored region again
_COVERED = (0.3, 0.6, 1.0)
_EXPLORED = (0.45, 0.75, 0.45)
_WALL = (0.1, 0.1, 0.1)
_OBSTACLE = (0.3, 0.3, 0.3)

Out = tuple[str, dict[str, Any], int]  # (topic, message, log time in ns)


@dataclass(frozen=True)
class ViewTeam:
    """What the viewer is told beyond the bus: the team (ranges, body radius) and, maybe, the map."""

    ids: tuple[str, ...] = ()
    ranges: Mapping[str, float] = field(default_factory=dict)
    radius: float = 0.15
    boundary: np.ndarray | None = None
    obstacles: tuple[np.ndarray, ...] = ()
    source: str = ""  # where the map came from, for the log

    @classmethod
    def of(cls, sc: Scenario, *, source: str = "") -> ViewTeam:
        return cls(
            ids=tuple(sc.ids),
            ranges={r.id: float(r.range) for r in sc.robots},
            radius=float(sc.radius),
            boundary=np.asarray(sc.boundary, dtype=float),
            obstacles=tuple(np.asarray(o, dtype=float) for o in sc.obstacles),
            source=source or sc.source,
        )


class ViewModel:
    """A run as the viewer sees it; ``feed`` it the run's messages, ask for ``scene``/``explored``."""

    def __init__(self, team: ViewTeam | None = None) -> None:
        self.team = team or ViewTeam()
        self.states: dict[str, RobotState] = {}  # newest per robot
        self.targets: Targets | None = None  # newest
        self.decided: dict[str, np.ndarray] = {}  # a distributed run's newest target of each robot, its own
        self.step = -1  # newest step with targets
        self.lost: set[str] = set()
        self.dropped: Counter[str] = Counter()  # messages that did not decode, by reason
        self.done = False
        self._order: list[str] = list(self.team.ids)  # colour index: the team first, others as they appear
        self._drawn: set[str] = set()  # robot entities the client has
        self._seen: BaseGeometry = Polygon()
        self._pending: list[Polygon] = []  # polygons not yet merged into _seen
        self._version = self._sent = 0  # of _seen: merged, and last sent
        self._added: dict[str, tuple[float, float]] = {}  # pose of each robot's polygon merged last
        self._map: dict[str, Any] | None = None

    def _index(self, rid: str) -> int:
        if rid not in self._order:
            self._order.append(rid)
        return self._order.index(rid)

    def intro(self, t_ns: int) -> list[Out]:
        """The log lines a client should read first: what the map shown is."""
        if self.team.boundary is not None:
            what = f"map: from {self.team.source} (the viewer reads it; the controller never does)"
        else:
            what = "map: not known to this viewer (no scenario given): the scene shows only what the robots report"
        return [(fx.EVENTS_TOPIC, fx.log_line(what, "viewer", t_ns), t_ns)]

    def feed(self, key: str, payload: bytes, t_ns: int) -> list[Out]:
        """One sample from the run's key space; returns the J point or log line it makes, if any."""
        if key.split("/")[2:3] == ["alive"]:
            return []
        try:
            msg = decode(payload)
        except ProtocolError as exc:
            self.dropped[f"malformed:{exc.reason}"] += 1
            return []
        if isinstance(msg, RobotState):
            if keys.parse_robot_state(key) != msg.robot_id:
                self.dropped["spoofed_key"] += 1
                return []
            self.states[msg.robot_id] = msg
            self._index(msg.robot_id)
            last = self._added.get(msg.robot_id)
            if last is None or math.dist(last, msg.pose) >= _MOVED:
                # A robot that stands still sees nothing new (but noise): its polygon is not merged again.
                poly = as_polygon(msg.polygon)
                if not poly.is_empty:
                    self._pending.append(poly if poly.is_valid else shapely.make_valid(poly))
                    self._added[msg.robot_id] = msg.pose
            return []
        if isinstance(msg, Targets):
            if msg.step < self.step:
                return []  # a resend or a stale copy
            self.targets, self.step = msg, msg.step
            robots = sum(1 for r in msg.robot_ids if r not in self.lost)
            return [(fx.COVERAGE_TOPIC, fx.coverage_value(msg.J, msg.step, t_ns, robots=robots), t_ns)]
        if isinstance(msg, Coverage):  # a distributed run: the monitor's J
            if msg.step < self.step:
                return []
            self.step = msg.step
            return [(fx.COVERAGE_TOPIC, fx.coverage_value(msg.J, msg.step, t_ns, robots=len(msg.robot_ids)), t_ns)]
        if isinstance(msg, Decision):
            if keys.parse_decision(key) == msg.robot_id:
                self.decided[msg.robot_id] = np.array(msg.target)
            return []
        if isinstance(msg, Event):
            if keys.parse_event(key) != msg.source:
                self.dropped["spoofed_key"] += 1
                return []
            return self._event(msg, t_ns)
        return []

    def _event(self, ev: Event, t_ns: int) -> list[Out]:
        if ev.kind == "lost" and ev.robot_id:
            self.lost.add(ev.robot_id)
        elif ev.kind == "joined" and ev.robot_id:
            self.lost.discard(ev.robot_id)
        elif ev.kind == "joined":
            self.lost.discard(ev.source)
        if ev.kind == "done" and ev.source == "coordinator":
            self.done = True
        words = [ev.kind]
        if ev.robot_id and ev.robot_id != ev.source:
            words.append(f"robot {ev.robot_id}")
        if ev.step >= 0:
            words.append(f"at step {ev.step}")
        text = " ".join(words) + (f": {ev.detail}" if ev.detail else "")
        return [(fx.EVENTS_TOPIC, fx.log_line(text, ev.source, t_ns, level=fx.LOG_LEVEL.get(ev.kind, 2)), t_ns)]

    def _map_entity(self, t_ns: int) -> dict[str, Any] | None:
        if self.team.boundary is None:
            return None
        if self._map is None:
            holes = [Polygon(o) for o in self.team.obstacles]
            lines = [fx.loop(self.team.boundary, _WALL, thickness=0.08)] + [fx.loop(o, _OBSTACLE, z=0.03, thickness=0.04) for o in self.team.obstacles]
            tris = [t for h in holes for t in fx.fill(h, _OBSTACLE, z=0.03, a=0.85)]
            self._map = fx.entity("map", 0, lines=lines, triangles=tris)
        return {**self._map, "timestamp": fx.time_of(t_ns)}

    def scene(self, t_ns: int) -> Out:
        """The ``/scene`` update of the newest step: map, area monitored now, robots, targets."""
        entities: list[dict[str, Any]] = []
        if (m := self._map_entity(t_ns)) is not None:
            entities.append(m)
        shown = {rid: st for rid, st in self.states.items() if rid not in self.lost}
        polys = [as_polygon(st.polygon) for st in shown.values()]
        polys = [p if p.is_valid else shapely.make_valid(p) for p in polys if not p.is_empty]
        now = shapely.union_all(polys) if polys else Polygon()
        entities.append(fx.entity("coverage", t_ns, triangles=fx.fill(now, _COVERED, z=0.0, a=0.3)))
        goal: dict[str, np.ndarray] = dict(self.decided)
        if self.targets is not None:
            goal = {rid: self.targets.targets[i] for i, rid in enumerate(self.targets.robot_ids)}
        d = 2.0 * self.team.radius
        for rid, st in shown.items():
            rgb = fx.colour(self._index(rid))
            x, y = float(st.pose[0]), float(st.pose[1])
            r = self.team.ranges.get(rid)
            label = f"{rid} ({r:g} m)" if r is not None else rid
            lines = [fx.loop(st.polygon, rgb, z=0.01, thickness=0.03, a=0.9)] if len(st.polygon) >= 3 else []
            if r is not None:
                a = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
                lines.append(fx.loop(np.c_[x + r * np.cos(a), y + r * np.sin(a)], rgb, z=0.01, thickness=0.015, a=0.5))
            arrows = [a for a in [fx.arrow((x, y), goal[rid], rgb)] if a is not None] if rid in goal else []
            entities.append(
                fx.entity(f"robot/{rid}", t_ns, spheres=[fx.sphere(x, y, d, rgb)], texts=[fx.text(x, y, 3 * self.team.radius, label, rgb)], lines=lines, arrows=arrows)
            )
        gone = sorted(self._drawn - set(shown))
        self._drawn = set(shown)
        return (fx.SCENE_TOPIC, {"deletions": [fx.deletion(f"robot/{rid}", t_ns) for rid in gone], "entities": entities}, t_ns)

    def merge(self) -> None:
        """Fold the polygons reported since the last call into the explored region."""
        if self._pending:
            merged = shapely.union_all([self._seen, *self._pending])
            self._seen = merged.simplify(0.01, preserve_topology=True)  # bounded detail on long runs
            self._pending = []
            self._version += 1

    def explored(self, t_ns: int, *, again: bool = False) -> Out | None:
        """The ``/explored`` update: the union of every polygon reported so far; None if the
        client has it already (unless ``again``: for a client that just subscribed)."""
        self.merge()
        if self._seen.is_empty or (self._version == self._sent and not again):
            return None
        self._sent = self._version
        ent = fx.entity("explored", t_ns, triangles=fx.fill(self._seen, _EXPLORED, z=-0.01, a=0.25), lines=fx.outline(self._seen, _EXPLORED, z=-0.01, a=0.8))
        return (fx.EXPLORED_TOPIC, {"deletions": [], "entities": [ent]}, t_ns)


class Sink(Protocol):
    """Where a viewer's messages go: a Foxglove server, a file, a list in a test."""

    def log(self, topic: str, message: dict[str, Any], log_time: int) -> None: ...

    def wanted(self, topic: str) -> bool:
        """Whether anyone reads ``topic`` now (a scene nobody watches is not drawn)."""
        ...


class MemorySink:
    """Keeps every message: for unit tests."""

    def __init__(self) -> None:
        self.messages: list[Out] = []

    def log(self, topic: str, message: dict[str, Any], log_time: int) -> None:
        self.messages.append((topic, message, log_time))

    def wanted(self, topic: str) -> bool:
        return True


def _schema_bytes(name: str) -> bytes:
    return json.dumps(fx.SCHEMAS[name]).encode()


class _Listener(ServerListener):
    """The server's callbacks (on its own threads), handed to whoever set them on the server."""

    def __init__(self, server: FoxgloveServer) -> None:
        self.server = server

    def on_subscribe(self, client: Any, channel: Any) -> None:
        if (cb := self.server.subscribed) is not None:
            cb(str(channel.topic))

    def on_playback_control_request(self, req: Any) -> Any:
        return cb(req) if (cb := self.server.control) is not None else None


class FoxgloveServer:
    """The Foxglove WebSocket server (foxglove-sdk) with this viewer's channels.

    ``port`` 0 picks a free one (see :attr:`port`). The SDK keeps a bounded
    queue per client and drops its oldest messages when a client is slow, so
    ``log`` never waits for a client. ``subscribed(topic)`` is called when a
    client subscribes; ``control(request)`` answers the app's playback bar
    (with ``time_range``, the recording's first and last log time).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, *, name: str = "swarm", time_range: tuple[int, int] | None = None) -> None:
        import foxglove
        from foxglove.websocket import Capability

        self.subscribed: Callable[[str], None] | None = None
        self.control: Callable[[Any], Any] | None = None
        self._ctx = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, context=self._ctx, capabilities=[Capability.Time], server_listener=_Listener(self), playback_time_range=time_range
            )
        except Exception as exc:  # the SDK's own errors (address in use, bad host)
            raise LogError(f"cannot serve the Foxglove view on {host}:{port}: {exc}") from exc
        self.host = host
        self._channels = {
            topic: foxglove.Channel(topic, schema=foxglove.Schema(name=schema, encoding="jsonschema", data=_schema_bytes(schema)), message_encoding="json", context=self._ctx)
            for topic, schema in fx.TOPICS.items()
        }

    @property
    def port(self) -> int:
        return int(self.server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def log(self, topic: str, message: dict[str, Any], log_time: int) -> None:
        self._channels[topic].log(json.dumps(message).encode(), log_time=max(0, int(log_time)))

    def wanted(self, topic: str) -> bool:
        return bool(self._channels[topic].has_sinks())  # a client subscribed to it

    def time(self, t_ns: int) -> None:
        self.server.broadcast_time(max(0, int(t_ns)))

    def playback(self, state: Any) -> None:
        self.server.broadcast_playback_state(state)

    def close(self) -> None:
        self.server.stop()


class LiveView:
    """Serves a running swarm to ``sink``; ``run()`` until ``stop()``, SIGINT, or (``until_done``) the run's end."""

    def __init__(
        self,
        bus: Bus,
        sink: Sink,
        *,
        run: str,
        team: ViewTeam | None = None,
        clock: Clock | None = None,
        max_hz: float = 10.0,
        explored_every: float = 1.0,
        until_done: bool = False,
        say: Callable[[str], None] | None = None,
        url: str = "",
        queue_size: int = QUEUE,
    ) -> None:
        self.bus, self.sink, self.run_id, self.url = bus, sink, run, url
        self.model = ViewModel(team)
        self.clock = clock or SystemClock()
        self.max_hz, self.explored_every, self.until_done = max_hz, explored_every, until_done
        self.say = say
        self.queue: deque[tuple[str, bytes, int]] = deque(maxlen=queue_size)
        self.overflow = 0  # samples dropped because the viewer was behind
        self.scenes = 0  # scenes drawn
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._again = threading.Event()  # a client subscribed: send it the current state
        if isinstance(sink, FoxgloveServer):
            sink.subscribed = self._subscribed

    def _subscribed(self, topic: str) -> None:
        self._again.set()
        self._wake.set()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    def _push(self, key: str, payload: bytes) -> None:
        # On the transport's thread: append and return. A full deque drops its oldest.
        if len(self.queue) == self.queue.maxlen:
            self.overflow += 1
        self.queue.append((key, payload, self.clock.now_ns()))
        self._wake.set()

    def run(self) -> int:
        """Serve until stopped; returns the number of scenes drawn."""
        subs = [self.bus.subscribe(keys.run_space(self.run_id), self._push)]
        t0 = self.clock.now_ns()
        for out in self.model.intro(t0):
            self.sink.log(*out)
        self.bus.publish(keys.event(self.run_id, "viewer"), Event(kind="ready", source="viewer", detail=self.url, t_ns=t0).to_msgpack())
        last_scene = last_explored = 0.0
        drawn_step = -1
        redraw = False  # a client just subscribed: draw the scene now
        try:
            while not self._stop.is_set():
                self._wake.wait(0.2)
                self._wake.clear()
                while self.queue:
                    key, payload, t_ns = self.queue.popleft()
                    for out in self.model.feed(key, payload, t_ns):
                        self.sink.log(*out)
                now = time.monotonic()
                final = self.model.done
                if self._again.is_set():
                    time.sleep(0.2)  # a client subscribes to its channels one after another
                    self._again.clear()
                    for out in self.model.intro(self._t()):
                        self.sink.log(*out)
                    if (again := self.model.explored(self._t(), again=True)) is not None:
                        self.sink.log(*again)
                    redraw = True
                due = redraw or (self.model.step > drawn_step and (final or now - last_scene >= 1.0 / self.max_hz))
                redraw = False
                if due and not self.sink.wanted(fx.SCENE_TOPIC):
                    drawn_step = self.model.step  # nobody watches: nothing to draw
                elif due:
                    self.sink.log(*self.model.scene(self._t()))
                    if isinstance(self.sink, FoxgloveServer):
                        self.sink.time(self._t())  # the server advertises Time: the app's clock is the run's
                    self.scenes += 1
                    drawn_step, last_scene = self.model.step, now
                if final or now - last_explored >= self.explored_every:
                    if not self.sink.wanted(fx.EXPLORED_TOPIC):
                        self.model.merge()  # kept up to date for whoever subscribes later
                    elif (ex := self.model.explored(self._t())) is not None:
                        self.sink.log(*ex)
                    last_explored = now
                if self.model.step > drawn_step:
                    self._wake.set()  # a scene is due: come back for it without waiting for a message
                    time.sleep(min(0.05, 1.0 / self.max_hz))
                if final and self.until_done:
                    time.sleep(0.5)  # let the server send the last frames
                    break
                if final and self.say is not None:
                    self.say("viewer: the run is done; still serving its last state (Ctrl-C to stop)")
                    self.say = None
        except KeyboardInterrupt:
            pass
        finally:
            for s in subs:
                s.close()
        return self.scenes

    def _t(self) -> int:
        return self.model.targets.t_ns if self.model.targets is not None and self.model.targets.t_ns else self.clock.now_ns()


class Playback:
    """Plays a recording to a Foxglove server: recorded pace times ``rate``, seekable.

    The Foxglove app's playback bar (play, pause, speed, seek) drives it through
    :meth:`on_playback_control_request`; :meth:`seek` before :meth:`play` starts
    it there (``--seek STEP``: :meth:`time_of_step`). The recording is held in
    memory.
    """

    def __init__(self, rec: Recording, *, team: ViewTeam | None = None, rate: float = 1.0, max_hz: float = 20.0) -> None:
        self.rec, self.team, self.rate, self.max_hz = rec, team, rate, max_hz
        self.messages: list[Recorded] = [m for m in rec.messages if m.kind in _SHOWN]
        if not self.messages:
            raise LogError(f"{rec.path}: nothing to show (no states, targets or events recorded)")
        self.start_ns, self.end_ns = self.messages[0].log_time, self.messages[-1].log_time
        self.steps: dict[int, int] = {}  # step -> log time of its targets
        for m in self.messages:
            if m.kind in ("targets", "coverage"):
                try:
                    msg = decode(m.data)
                except ProtocolError:
                    continue
                if isinstance(msg, Targets | Coverage):
                    self.steps.setdefault(msg.step, m.log_time)
        self._lock = threading.Lock()
        self._seek: int | None = None
        self._playing = True
        self.position = self.start_ns  # log time played up to
        self.scenes = 0

    def time_of_step(self, step: int) -> int:
        if step not in self.steps:
            last = max(self.steps, default=-1)
            raise LogError(f"--seek {step}: the recording has steps 0-{last}")
        return self.steps[step]

    # --- foxglove.websocket.ServerListener ---------------------------------------------

    def on_playback_control_request(self, req: Any) -> Any:
        from foxglove.websocket import PlaybackCommand

        with self._lock:
            if req.seek_time is not None:
                self._seek = int(req.seek_time)
            if req.playback_speed:
                self.rate = float(req.playback_speed)
            self._playing = req.playback_command == PlaybackCommand.Play
        return self._state(did_seek=req.seek_time is not None, request_id=req.request_id)

    def _state(self, *, did_seek: bool = False, request_id: str | None = None, ended: bool = False) -> Any:
        from foxglove.websocket import PlaybackState, PlaybackStatus

        status = PlaybackStatus.Ended if ended else PlaybackStatus.Playing if self._playing else PlaybackStatus.Paused
        return PlaybackState(status=status, current_time=int(self.position), playback_speed=float(self.rate), did_seek=did_seek, request_id=request_id)

    # --- playing -------------------------------------------------------------------------

    def seek(self, t_ns: int) -> None:
        with self._lock:
            self._seek = int(t_ns)

    def _catch_up(self, model: ViewModel, upto: int) -> int:
        """Feed everything before ``upto`` into a fresh model, quietly; the index to go on from."""
        i = 0
        while i < len(self.messages) and self.messages[i].log_time < upto:
            m = self.messages[i]
            model.feed(m.topic, m.data, m.log_time)
            i += 1
        return i

    def play(
        self, sink: FoxgloveServer | MemorySink, *, stop: threading.Event | None = None, idle: Callable[[], None] | None = None, waiting: Callable[[], None] | None = None
    ) -> int:
        """Play to the end, then hold the last frame until ``stop`` is set; returns scenes drawn.

        On a server it starts when the first client subscribes (``waiting`` is called
        once before), so a viewer that connects late does not miss the run.
        """
        stop = stop or threading.Event()
        if isinstance(sink, FoxgloveServer):
            client = threading.Event()
            sink.subscribed = lambda topic: client.set()
            sink.control = self.on_playback_control_request
            if waiting is not None:
                waiting()
            while not client.wait(0.2):
                if stop.is_set():
                    return 0
            time.sleep(0.3)  # a client subscribes to its channels one after another
        model = ViewModel(self.team)
        for out in model.intro(self.start_ns):
            sink.log(*out)
        i, wall0, rec0 = 0, time.monotonic(), self.start_ns
        if self._seek is None:
            self._draw(model, sink)  # the map at once
        last_scene, drawn_step, ended = 0.0, -1, False
        while not stop.is_set():
            with self._lock:
                seek, self._seek = self._seek, None
                playing, rate = self._playing, self.rate
            if seek is not None:
                model = ViewModel(self.team)
                i = self._catch_up(model, max(self.start_ns, min(seek, self.end_ns + 1)))
                self.position = max(self.start_ns, min(seek, self.end_ns))
                wall0, rec0, ended = time.monotonic(), self.position, False
                self._draw(model, sink)
                drawn_step = model.step
            if not playing or i >= len(self.messages):
                if i >= len(self.messages) and not ended:
                    if model.step > drawn_step:
                        self._draw(model, sink)
                    ended = True
                    if isinstance(sink, FoxgloveServer):
                        sink.playback(self._state(ended=True))
                    if idle is not None:
                        idle()
                time.sleep(0.05)
                wall0, rec0 = time.monotonic(), self.position  # paused: the clock stops with it
                continue
            m = self.messages[i]
            if rate > 0:
                ahead = (m.log_time - rec0) / 1e9 / rate - (time.monotonic() - wall0)
                if ahead > 0:
                    time.sleep(min(ahead, 0.05))
                    continue  # check for seek and pause while waiting
            for out in model.feed(m.topic, m.data, m.log_time):
                sink.log(*out)
            self.position = m.log_time
            i += 1
            now = time.monotonic()
            if model.step > drawn_step and now - last_scene >= 1.0 / self.max_hz:
                self._draw(model, sink)
                drawn_step, last_scene = model.step, now
        return self.scenes

    def _draw(self, model: ViewModel, sink: FoxgloveServer | MemorySink) -> None:
        """The scene and explored region at the current position, and the app's clock set to it."""
        sink.log(*model.scene(self.position))
        if (out := model.explored(self.position)) is not None:
            sink.log(*out)
        if isinstance(sink, FoxgloveServer):
            sink.time(self.position)
        self.scenes += 1


def export_foxglove(rec: Recording, out: str | Path, *, explored_every: int = 10) -> int:
    """Write the Foxglove view of a recording to ``out`` (MCAP): a scene and a J point per step,
    the explored region every ``explored_every`` steps and at the end, every event. Returns the
    messages written."""
    from mcap.writer import CompressionType, Writer

    sc = scenario_of(rec)
    model = ViewModel(ViewTeam.of(sc, source=f"{rec.path} (metadata)"))
    out = Path(out)
    n = 0
    with open(out, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="swarm-coverage foxglove export")
        for name, data in rec.metadata.items():
            w.add_metadata(name, data)
        schema_ids = {name: w.register_schema(name, "jsonschema", _schema_bytes(name)) for name in fx.SCHEMAS}
        channels = {topic: w.register_channel(topic, "json", schema_ids[schema]) for topic, schema in fx.TOPICS.items()}

        def put(topic: str, message: dict[str, Any], t_ns: int) -> None:
            nonlocal n
            w.add_message(channels[topic], log_time=t_ns, publish_time=t_ns, data=json.dumps(message).encode(), sequence=n)
            n += 1

        first = rec.messages[0].log_time if rec.messages else 0
        for o in model.intro(first):
            put(*o)
        last_t = first
        for m in rec.messages:
            if m.kind not in _SHOWN:
                continue
            before = model.step
            for o in model.feed(m.topic, m.data, m.log_time):
                put(*o)
            last_t = m.log_time
            if model.step > before:
                put(*model.scene(m.log_time))
                if model.step % explored_every == 0 and (e := model.explored(m.log_time)) is not None:
                    put(*e)
        if (e := model.explored(last_t)) is not None:
            put(*e)
        w.finish()
    return n
