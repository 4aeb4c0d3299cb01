"""``swarm run``: start a recorder, a coordinator and one process per robot, then reap them.

The launcher's own Zenoh session is the hub: it listens on
``tcp/127.0.0.1:<port>``. With ``topology="router"`` (the default) it is a Zenoh
router and every child its client (listening nowhere); with ``"mesh"`` it is a
peer, every child listens on an ephemeral loopback port and connects to it, and
the peers gossip into a full mesh. Children are started
with ``[sys.executable, "-m", ...]`` (spawn, never fork after Zenoh is open),
each in its own session so a terminal Ctrl-C reaches only the launcher, which
then stops them all: SIGINT, a bounded wait, SIGTERM, then SIGKILL with a
warning. No child outlives the launcher, on any path.

A coordinator that dies before the run is over (killed, or exiting non-zero
without reporting an error) is resumed from the run's recording, as
``swarm coordinator --resume`` does by hand, at most ``max_resumes`` times;
``summary.json`` lists each death under ``resumed``.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from swarm.app.spawner import ForkedProcess, Spawner, become_subreaper
from swarm.domain.errors import LogError, SwarmError
from swarm.domain.scenario import Scenario
from transport import keys
from transport.inbox import Inbox
from transport.messages import Coverage, Decision, Event, ProtocolError, RobotState, Targets, decode
from transport.security import SecureConfig
from transport.zenoh_bus import ZenohBus, ZenohOptions

if TYPE_CHECKING:
    from logs.replay import RecordedProgress

__all__ = ["Launcher", "Child", "free_port", "summary_from_recording", "LaunchError", "MAX_RESUMES"]

MAX_RESUMES = 3  # coordinator deaths survived per run; one more aborts it


class LaunchError(SwarmError):
    """A child process failed to start, failed, or the run did not complete."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Child:
    role: str
    id: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen[bytes] | ForkedProcess | None = None
    _log: IO[bytes] | None = None
    joins_after: int | None = None  # a robot started to join: how many events had been seen then

    @property
    def pid(self) -> int:
        return self.proc.pid if self.proc else -1

    def start(self, env: dict[str, str]) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            self.argv, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )

    def fork(self, spawner: Spawner, env: dict[str, str]) -> None:
        """Start by the spawner instead (``argv`` is then ``[python, -m, swarm, ...]``); it writes the log."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self.proc = spawner.spawn(self.argv[3:], str(self.log_path), env)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def tail(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(f"    {line}" for line in lines[-n:])

    def close_log(self) -> None:
        if self._log:
            self._log.close()
            self._log = None


def _signal_group(child: Child, sig: int) -> None:
    if child.proc is None:
        return
    try:
        os.killpg(child.proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def reap(children: Sequence[Child], *, grace: float = 5.0, warn: Callable[[str], None] | None = None) -> None:
    """Stop every child still running: SIGINT, wait, SIGTERM, wait, SIGKILL (warned)."""
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        running = [c for c in children if c.alive()]
        if not running:
            break
        if sig == signal.SIGKILL and warn:
            warn("killing " + ", ".join(f"{c.role} {c.id} (pid {c.pid})" for c in running) + " after SIGTERM was ignored")
        for c in running:
            _signal_group(c, sig)
        deadline = time.monotonic() + wait
        for c in running:
            assert c.proc is not None
            try:
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    for c in children:
        # Grandchildren in the same process group die with it.
        _signal_group(c, signal.SIGKILL) if c.proc and c.proc.poll() is None else None
        if c.proc is not None:
            try:
                c.proc.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                pass
        c.close_log()


@dataclass
class Launcher:
    """One multi-process run of a scenario. Use as a context manager or call ``run()``."""

    scenario_ref: str
    scenario: Scenario
    out: Path
    port: int = 0
    run_id: str = ""
    step_timeout: float = 30.0
    startup_timeout: float = 60.0
    zenoh_config: Path | None = None
    secure: Path | None = None  # a 'swarm certs' directory: mutual TLS + access control, one certificate per process
    progress: Callable[[int, int, float, str], None] | None = None
    max_resumes: int = MAX_RESUMES
    resume_timeout: float = 15.0  # seconds for the recording to show a dead coordinator gone
    view: str | None = None  # HOST:PORT: a viewer process serves the run to Foxglove there
    topology: str = "router"  # router: the hub routes, the children are its clients; mesh: peers linked to each other
    distributed: bool = False  # the robots decide (robot_agent.peer); the coordinator only monitors J
    lockstep: bool = False  # distributed: every robot waits for every state of the same step (deterministic)
    warn: Callable[[str], None] = field(default=lambda msg: print(f"swarm run: warning: {msg}", file=sys.stderr))
    children: list[Child] = field(default_factory=list)
    bus: ZenohBus | None = None
    J: list[float] = field(default_factory=list)  # live, from the targets seen

    def __post_init__(self) -> None:
        self._reported: list[Child] = []
        self.last_step = -1  # newest step whose targets were seen (live)
        self.events: list[Event] = []  # every event seen (live)
        self.port = self.port or free_port()
        self.run_id = self.run_id or f"{keys_safe(self.scenario.name)}-{secrets.token_hex(3)}"
        self.inbox = Inbox()
        self.alive_robots: set[str] = set()
        self._state_payloads: dict[str, bytes] = {}  # latest state per robot id (from its key), decoded when asked
        self.resumed: list[dict[str, Any]] = []  # each coordinator death survived: step, cause
        self._clean_exit: dict[int, float] = {}  # coordinator pid -> when it was first seen exited with 0
        self._coordinator_tokens = 0  # coordinator liveliness tokens seen appearing (live)
        self._coordinator_events = 0  # len(self.events) when the newest coordinator started

    @property
    def lease_ms(self) -> int:
        """Zenoh link lease for every process of this run.

        Keep-alives go over every link of the full mesh, (M + 3)^2 / 2 of them, and a
        lease shorter than the busiest process's scheduling delays makes links expire
        under load: measured here, a 66-process mesh with a 1 s lease spent 1.75 of 2
        cores on keep-alives and dropped links, with 10 s it was quiet. A killed
        process is seen at once either way (its sockets close); only a hung one
        waits for the lease.
        """
        return max(2000, 125 * len(self.scenario.robots))

    @property
    def hub(self) -> str:
        return f"{'tls' if self.secure else 'tcp'}/127.0.0.1:{self.port}"

    @property
    def mcap_path(self) -> Path:
        return self.out / "run.mcap"

    def _common(self) -> list[str]:
        sc = self.scenario
        args = [
            self.scenario_ref,
            "--run-id", self.run_id,
            "--connect", self.hub,
            "--iterations", str(sc.optimizer.iterations),
            "--seed", str(sc.seed),
            "--algorithm", sc.optimizer.algorithm,
        ]  # fmt: skip
        args += ["--lease-ms", str(self.lease_ms)]
        if self.topology == "router":
            args += ["--mode", "client"]
        if self.zenoh_config:
            args += ["--zenoh-config", str(self.zenoh_config)]
        if self.secure:
            args += ["--secure", str(self.secure)]  # each child presents its own certificate (by role, robots by id)
        return args

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        env["SWARM_PARENT_PID"] = str(os.getpid())  # children stop if the launcher vanishes
        return env

    def _spawn(self, role: str, ident: str, argv: list[str], *, suffix: str = "", spawner: Spawner | None = None) -> Child:
        child = Child(role, ident, [sys.executable, "-m", *argv], self.out / "logs" / f"{role}-{ident}{suffix}.log")
        if spawner is not None:
            try:
                child.fork(spawner, self._env())
            except OSError as exc:
                self.warn(f"{exc}; starting {role} {ident} as a new interpreter")
                child.start(self._env())
        else:
            child.start(self._env())
        self.children.append(child)
        return child

    def __enter__(self) -> Launcher:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Open the hub, start the recorder, then the coordinator and the robots; wait until ready."""
        self._old_handlers = _interrupt_on_termination()
        self.out.mkdir(parents=True, exist_ok=True)
        # The team's robots are forked from one interpreter that imported them once (see
        # swarm.app.spawner); it starts now, before this process has a Zenoh session.
        spawner = Spawner(self._env()) if become_subreaper() else None
        try:
            self._start(spawner)
        finally:
            if spawner is not None:
                spawner.close()

    def _start(self, spawner: Spawner | None) -> None:
        router = self.topology == "router"
        self.bus = ZenohBus(
            ZenohOptions(
                listen=[self.hub],
                mode="router" if router else "peer",
                config_file=self.zenoh_config,
                lease_ms=self.lease_ms,
                # A routing hub relays everyone's messages: it needs the router's rights, not the launcher's.
                secure=SecureConfig.load(self.secure, "router" if router else "launcher", self.run_id) if self.secure else None,
            )
        )
        # One subscription per key, each message decoded once (the launcher shares the cores).
        self.bus.subscribe(keys.targets(self.run_id), self._on_targets)
        self.bus.subscribe(keys.coverage(self.run_id), self._on_coverage)
        self.bus.subscribe(keys.events(self.run_id), self.inbox.callback("event"))
        self.bus.subscribe(keys.robot_states(self.run_id), self._on_state)
        self.bus.subscribe(keys.events(self.run_id), self._on_event)
        self.bus.watch_tokens(keys.alive_all(self.run_id), lambda k, up: self.inbox.put("alive", (k, up)))
        self.bus.watch_tokens(keys.alive(self.run_id, "coordinator"), self._on_coordinator_token)
        m = len(self.scenario.robots)
        common = self._common()
        self._spawn("recorder", "recorder", ["swarm", "record", *common, "--out", str(self.mcap_path), "--until-done", str(m)])
        self._wait_event(lambda ev: ev.kind == "ready" and ev.source == "recorder", "the recorder to start")
        if self.view is not None:
            self._start_viewer(common)
        timeouts = ["--startup-timeout", str(self.startup_timeout)]
        self._spawn_coordinator()
        for r in self.scenario.robots:
            self._spawn("robot", r.id, ["swarm", "robot", *common, "--id", r.id, *self._robot_role(), *timeouts], spawner=spawner)
        if spawner is not None:
            spawner.close()  # the team is started; a robot joining later is a new interpreter
        self._wait_event(lambda ev: ev.kind == "ready" and ev.source == "coordinator", f"the coordinator and {m} robots to be ready")

    def _start_viewer(self, common: list[str]) -> None:
        """The viewer subscribes like the recorder; the run starts once it serves (or fails if it cannot)."""
        viewer = self._spawn("viewer", "viewer", ["swarm", "view", *common, "--serve", str(self.view), "--until-done"])

        def died() -> Event | None:
            if viewer.proc is not None and viewer.proc.poll() is not None:
                self._reported.append(viewer)
                tail = viewer.tail()
                raise LaunchError(f"the viewer (pid {viewer.pid}) {_cause(viewer.proc.returncode)} before serving --view {self.view}; its log {viewer.log_path}" + (f":\n{tail}" if tail else " is empty"))
            return None

        ev = self._wait_event(lambda ev: ev.kind == "ready" and ev.source == "viewer", f"the viewer to serve {self.view}", unheard=died)
        print(f"swarm run: live view at {ev.detail or self.view}: in Foxglove, Open connection -> Foxglove WebSocket (layout: docs/foxglove-layout.json); it ends with the run", file=sys.stderr, flush=True)

    def _robot_role(self, *, join: bool = False) -> list[str]:
        """How a robot process takes part: following the coordinator, or deciding for itself."""
        if not self.distributed:
            return ["--wait-for", "coordinator,recorder"]
        # The monitor is waited for at the start only, so its log of J begins at step 0;
        # a robot joining later needs no one but the recorder (the monitor may be gone).
        return ["--distributed", "--wait-for", "recorder" if join else "coordinator,recorder", *(["--lockstep"] if self.lockstep else [])]

    def _spawn_coordinator(self, *, resume: bool = False) -> Child:
        n = sum(1 for c in self.children if c.role == "coordinator")
        argv = ["swarm", "coordinator", *self._common(), "--wait-for", "recorder", "--step-timeout", str(self.step_timeout)]
        argv += ["--startup-timeout", str(self.startup_timeout)]
        if self.distributed:
            argv += ["--monitor"]
        if resume:
            argv += ["--resume", str(self.mcap_path)]
        self._coordinator_events = len(self.events)
        return self._spawn("coordinator", "coordinator", argv, suffix=f".{n}" if n else "")

    def _on_coordinator_token(self, key: str, up: bool) -> None:
        if up:
            self._coordinator_tokens += 1

    def _on_event(self, key: str, payload: bytes) -> None:
        try:
            ev = Event.from_msgpack(payload)
        except ProtocolError:
            return
        if ev.source == keys.parse_event(key):  # who sent it is the key, not what it says
            self.events.append(ev)

    def _on_targets(self, key: str, payload: bytes) -> None:
        try:
            msg = Targets.from_msgpack(payload)
        except ProtocolError:
            return
        self.last_step = max(self.last_step, msg.step)
        self.inbox.put("targets", msg)

    def _on_coverage(self, key: str, payload: bytes) -> None:
        try:
            msg = Coverage.from_msgpack(payload)
        except ProtocolError:
            return
        self.last_step = max(self.last_step, msg.step)
        self.inbox.put("coverage", msg)

    def _on_state(self, key: str, payload: bytes) -> None:
        rid = keys.parse_robot_state(key)
        if rid is not None:
            self._state_payloads[rid] = payload

    @property
    def states(self) -> dict[str, RobotState]:
        """The latest state each robot published (live): decoded here, only for whoever asks."""
        out = {}
        for rid, payload in list(self._state_payloads.items()):
            try:
                st = RobotState.from_msgpack(payload)
            except ProtocolError:
                continue
            if st.robot_id == rid:  # a state claiming another robot than its key: forged
                out[rid] = st
        return out

    def _check_children(self) -> None:
        """A robot or the recorder dying is reported and survived; a dead coordinator is resumed."""
        for c in list(self.children):
            if c.proc is None or c.proc.poll() in (None, 0) or c in self._reported:
                continue
            self._reported.append(c)
            if c.role == "coordinator" and self.distributed:
                self.warn(f"the monitor (pid {c.pid}) {_cause(c.proc.returncode)}; the robots go on, and the summary's J comes from the recorded states")
                continue
            if c.role == "coordinator":
                self._coordinator_died(c, f"the coordinator (pid {c.pid}) {_cause(c.proc.returncode)}")
                continue
            what = f"{c.role} {c.id} (pid {c.pid}) {_cause(c.proc.returncode)}"
            self.warn(f"{what}; the run goes on without it" + (" (the recording stops here)" if c.role == "recorder" else ""))

    def _coordinator_died(self, dead: Child, what: str) -> None:
        """Start a coordinator that resumes the run from the recording, or raise LaunchError.

        Not resumed: one that reported an error (it failed on its own terms: the
        recorder has stopped too), one whose run was over, one more death than
        ``max_resumes``. The recording is read once it shows the dead one's
        liveliness token gone: the recorder got everything the coordinator sent
        before that, and flushes it within half a second.
        """
        assert dead.proc is not None
        if self._run_over():
            self.warn(f"{what} after the run was done")
            return
        tail = dead.tail()
        log = f"its log {dead.log_path}" + (f":\n{tail}" if tail else " is empty")
        if any(ev.kind == "error" and ev.source == "coordinator" for ev in self.events[self._coordinator_events :]):
            raise LaunchError(f"{what} after reporting an error; {log}")
        if len(self.resumed) >= self.max_resumes:
            raise LaunchError(f"{what}: the coordinator died {len(self.resumed) + 1} times, giving up after {self.max_resumes} resumes; {log}")
        progress = self._recording_after_death(what)
        if progress.final:
            raise LaunchError(f"{what} after its final step {progress.next_step - 1}, before saying done; {log}")
        k = progress.next_step
        self.resumed.append({"step": k, "cause": _cause(dead.proc.returncode, short=True), "exit": dead.proc.returncode, "pid": dead.pid})
        fresh = k == 0  # nothing decided yet: a new coordinator starts the run afresh
        how = "starting a new one (no step decided yet)" if fresh else f"resuming it from {self.mcap_path} at step {k}"
        self.warn(f"{what}; {how} ({len(self.resumed)} of at most {self.max_resumes} resumes)")
        self._spawn_coordinator(resume=not fresh)

    def _recording_after_death(self, what: str) -> RecordedProgress:
        """The recording's progress once it shows every coordinator token seen so far withdrawn."""
        from logs.reader import stream_recording
        from logs.replay import progress_of

        key = keys.alive(self.run_id, "coordinator")
        deadline = time.monotonic() + self.resume_timeout
        while True:
            recorder = [c for c in self.children if c.role == "recorder"]
            if not recorder or not recorder[-1].alive():
                raise LaunchError(f"{what}; it cannot be resumed: the recorder is not running, so there is no recording to resume from")
            began = time.monotonic()  # a long recording takes a while to read: the last try starts after the deadline
            try:
                progress = progress_of(stream_recording(self.mcap_path))
                if progress.withdrawn[key] >= self._coordinator_tokens:
                    return progress
            except LogError:
                pass  # nothing whole written yet: the recorder flushes every half second
            if began >= deadline:
                raise LaunchError(f"{what}; it cannot be resumed: after {self.resume_timeout:g} s {self.mcap_path} still does not show it gone")
            time.sleep(0.1)

    def spawn_robot(self, robot_id: str, *, join: bool = True) -> Child:
        """Start (another) agent process for a robot of the team, e.g. one rejoining after a crash."""
        if robot_id not in self.scenario.ids:
            raise LaunchError(f"robot {robot_id!r} is not in the team ({', '.join(self.scenario.ids)})")
        if self._run_over():
            raise LaunchError(f"robot {robot_id} cannot join: the run is over (the coordinator is done)")
        extra = ["--join"] if join else []
        n = sum(1 for c in self.children if c.role == "robot" and c.id == robot_id)
        child = self._spawn("robot", robot_id, ["swarm", "robot", *self._common(), "--id", robot_id, *self._robot_role(join=join), *extra], suffix=f".{n}" if n else "")
        if join:
            child.joins_after = len(self.events)
        return child

    def _done_unheard(self) -> Event | None:
        """The coordinator's "done", read from the recording, when it exited cleanly but its
        event never reached us (the launcher was stopped, SIGSTOP, while it was said).

        None while the coordinator runs, and for 2 s after it exited (the event may still
        be on its way). A clean exit with no final step recorded 10 s later is an abort,
        not a wait of the whole run's budget (hours).
        """
        if self.distributed:
            return self._robots_finished()
        coordinators = [c for c in self.children if c.role == "coordinator"]
        c = coordinators[-1] if coordinators else None
        if c is None or c.proc is None or c.proc.poll() != 0:
            return None
        now = time.monotonic()
        exited = self._clean_exit.setdefault(c.pid, now)
        if now - exited < 2.0:
            return None
        from logs.reader import stream_recording
        from logs.replay import progress_of

        try:
            progress = progress_of(stream_recording(self.mcap_path))  # flushed by now: twice the recorder's half second
        except LogError:
            return None
        if not progress.final:
            if now - exited < 10.0:
                return None  # the recorder may lag under load: its last chunks are on their way
            raise LaunchError(f"the coordinator (pid {c.pid}) exited (status 0) before the run's final step: the recording stops at step {progress.next_step}")
        self.warn(f"the coordinator (pid {c.pid}) finished, but its 'done' never reached swarm run; the recording has the final step {progress.next_step - 1}")
        ev = Event(kind="done", source="coordinator", step=progress.next_step - 1, detail="read from the recording")
        self.events.append(ev)
        return ev

    def _monitor(self) -> Child | None:
        """The newest coordinator process (a distributed run's monitor), if one was started."""
        return next((c for c in reversed(self.children) if c.role == "coordinator"), None)

    def _robots_finished(self) -> Event | None:
        """A distributed run whose monitor is gone is over once every robot process has exited."""
        monitor = self._monitor()
        if monitor is None or monitor.alive() or any(c.alive() for c in self.children if c.role == "robot"):
            return None
        ev = Event(kind="done", source="coordinator", step=self.last_step, detail="every robot finished; the monitor was gone")
        self.events.append(ev)
        return ev

    def _run_over(self) -> bool:
        return any(ev.kind == "done" and ev.source == "coordinator" for ev in self.events)

    def _joined(self, c: Child) -> bool:
        """Whether a robot started to join was admitted (said "joined") after it started."""
        return c.joins_after is None or any(ev.kind == "joined" and ev.source == c.id for ev in self.events[c.joins_after :])

    def _handle(self, item: tuple[str, Any]) -> Event | None:
        kind, value = item
        if kind == "alive":
            key, up = value
            parsed = keys.parse_alive(key)
            if parsed and parsed[0] == "robot" and parsed[1]:
                (self.alive_robots.add if up else self.alive_robots.discard)(parsed[1])
            return None
        if kind in ("targets", "coverage"):  # decoded by _on_targets, _on_coverage already
            self.J.append(value.J)
            if self.progress:
                self.progress(value.step, self.scenario.optimizer.iterations, value.J, f"  robots alive {len(self.alive_robots)}/{len(self.scenario.robots)}")
            return None
        key, payload = value
        try:
            msg = decode(payload)
        except ProtocolError:
            return None
        if isinstance(msg, Event) and msg.source != keys.parse_event(key):
            return None  # an event claiming another sender than its key: forged
        if isinstance(msg, Event):
            if msg.kind == "error":
                raise LaunchError(f"{msg.source} reported an error at step {msg.step}: {msg.detail}")
            return msg
        return None

    def _wait_event(
        self, want: Callable[[Event], bool], what: str, timeout: float | None = None, unheard: Callable[[], Event | None] | None = None
    ) -> Event:
        """The first event ``want`` accepts; ``unheard`` may supply one the bus did not bring."""
        start = time.monotonic()
        deadline = start + (timeout or self.startup_timeout)
        next_say = start + 5.0
        while True:
            self._check_children()
            if unheard is not None and (ev := unheard()) is not None and want(ev):
                return ev
            item = self.inbox.get(min(0.2, deadline - time.monotonic()))
            if self.progress is not None and time.monotonic() >= next_say and self.last_step < 0:
                # Start-up is never silent: say what is awaited and who is there already.
                alive = f"{len(self.alive_robots)}/{len(self.scenario.robots)} robots up"
                print(f"swarm run: waiting for {what} ({alive}, {time.monotonic() - start:.0f} s of {timeout or self.startup_timeout:g} s)", file=sys.stderr, flush=True)
                next_say += 5.0
            if item is not None:
                ev = self._handle(item)
                if ev is not None and want(ev):
                    return ev
            elif time.monotonic() >= deadline:
                raise LaunchError(f"timed out after {timeout or self.startup_timeout:g} s waiting for {what}; logs in {self.out / 'logs'}")

    def wait(self) -> dict[str, Any]:
        """Follow the run to its end, reap everything, and write ``summary.json``.

        If the run is aborted (LaunchError) or interrupted (Ctrl-C, SIGTERM,
        SIGHUP), every child is reaped first and ``summary.json`` still says what
        was recorded, with ``aborted`` set to why.
        """
        t0 = time.perf_counter()
        budget = self.step_timeout * (self.scenario.optimizer.iterations + 2)
        try:
            self._wait_event(lambda ev: ev.kind == "done" and ev.source == "coordinator", "the coordinator to finish", timeout=budget, unheard=self._done_unheard)
        except LaunchError as exc:
            self.stop()  # the recorder finishes the file on SIGINT
            self._write_summary(self._aborted_summary(str(exc), loop_s=time.perf_counter() - t0))
            raise
        except KeyboardInterrupt:
            how = _interrupted.get("by", "SIGINT")
            self.stop()
            self._write_summary(self._aborted_summary(f"interrupted by {how}", loop_s=time.perf_counter() - t0))
            raise
        loop_s = time.perf_counter() - t0
        deadline = time.monotonic() + 30.0
        for c in self.children:  # everyone exits by itself after the final step
            assert c.proc is not None
            if not self._joined(c):
                continue  # started to join, but the run ended first: stop() reaps it at once
            if c.role == "recorder" and self.distributed and (m := self._monitor()) is not None and m.proc is not None and m.proc.poll() not in (None, 0):
                continue  # it waits for the dead monitor's "done": stop() seals the file at once
            try:
                c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.warn(f"{c.role} {c.id} did not exit after the run; stopping it")
        self._check_children()
        self.stop()
        summary = summary_from_recording(self.mcap_path, self.scenario)
        self._write_summary(summary, loop_s=loop_s)
        return summary

    def _write_summary(self, summary: dict[str, Any], *, loop_s: float | None = None) -> None:
        if loop_s is not None:
            summary["loop_s"] = round(loop_s, 4)
        summary["run_id"] = self.run_id
        if self.distributed:
            summary["distributed"] = {"lockstep": self.lockstep}
        summary["resumed"] = list(self.resumed)  # each coordinator death survived, in order
        summary["processes"] = [{"role": c.role, "id": c.id, "pid": c.pid, "exit": c.proc.returncode if c.proc else None} for c in self.children]
        (self.out / "summary.json").write_text(json.dumps(summary))

    def _aborted_summary(self, why: str, *, loop_s: float) -> dict[str, Any]:
        """What was recorded before the abort, and why; just the reason if the recording is unreadable."""
        try:
            summary = summary_from_recording(self.mcap_path, self.scenario)
        except SwarmError as exc:
            summary = {"scenario": self.scenario.name, "recording_error": str(exc)}
        summary["aborted"] = why
        summary["loop_s"] = round(loop_s, 4)
        return summary

    def stop(self) -> None:
        """Reap every child (idempotent) and close the hub."""
        try:
            reap(self.children, warn=self.warn)
        finally:
            if self.bus is not None:
                self.bus.close()
                self.bus = None
            for sig, handler in getattr(self, "_old_handlers", {}).items():
                signal.signal(sig, handler)
            self._old_handlers = {}

    def run(self) -> dict[str, Any]:
        t0 = time.perf_counter()
        try:
            self.start()
            summary = self.wait()
        finally:
            self.stop()
        summary["wall_s"] = round(time.perf_counter() - t0, 4)
        (self.out / "summary.json").write_text(json.dumps(summary))
        return summary


def _cause(returncode: int | None, *, short: bool = False) -> str:
    """How a child ended: "was killed by SIGKILL", "exited with status 1" (short: "SIGKILL", "exit status 1")."""
    if returncode is not None and returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        return name if short else f"was killed by {name}"
    return f"exit status {returncode}" if short else f"exited with status {returncode}"


_interrupted: dict[str, str] = {}  # the signal that interrupted the run, for its summary


def _interrupt_on_termination() -> dict[int, Any]:
    """Make SIGTERM and SIGHUP behave like Ctrl-C, so the children are reaped on them too."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}

    def interrupt(signum: int, frame: object) -> None:
        _interrupted["by"] = signal.Signals(signum).name
        raise KeyboardInterrupt

    return {sig: signal.signal(sig, interrupt) for sig in (signal.SIGTERM, signal.SIGHUP)}


def watch_parent() -> None:
    """In a child: stop if the launcher that started us disappears.

    Covers the one path the launcher cannot handle itself (it was SIGKILLed).
    SIGINT is first given its Python handler back (a ``swarm run &`` from a
    script hands its children SIGINT ignored); then on Linux the kernel sends
    SIGINT when the parent dies (``PR_SET_PDEATHSIG``), elsewhere a thread
    polling the parent id does. The child shuts down as on Ctrl-C; if it has
    not within 10 s, it exits anyway.
    """
    import threading

    expected = os.environ.get("SWARM_PARENT_PID")
    if not expected:
        return
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
    _parent_death_signal(signal.SIGINT)

    def watch() -> None:
        while os.getppid() == int(expected):
            time.sleep(0.5)
        # To the main thread itself, so a blocking wait there is interrupted too.
        signal.pthread_kill(threading.main_thread().ident or 0, signal.SIGINT)
        time.sleep(10.0)
        os._exit(1)  # it did not stop on the interrupt: an orphan must not run on

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _parent_death_signal(sig: int) -> None:
    """Linux: have the kernel send ``sig`` to this process when its parent dies."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(sig), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return  # the polling thread still covers it


def keys_safe(name: str) -> str:
    cleaned = "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in name)[:40]
    return cleaned or "run"


def summary_from_recording(path: Path, scenario: Scenario) -> dict[str, Any]:
    """The ``swarm sim``-shaped summary rebuilt from what the recorder wrote.

    ``positions`` are the poses the robots reported (equal to the true ones
    without pose noise); ``J_true`` is the noiseless J at those positions.
    The recording is read as a stream: memory holds a chunk of the file and,
    per step, what the summary keeps (J and the poses), never the messages.
    """
    from logs.reader import stream_recording
    from logs.replay import decode_recorded
    from swarm.app.sim import run_summary, true_coverage

    rec = stream_recording(path)
    ids = [r.id for r in scenario.robots]
    poses: dict[int, dict[str, tuple[float, float]]] = {}
    J: dict[int, float] = {}
    counts: dict[str, int] = {}
    dropped: dict[str, int] = {}
    faults: list[dict[str, Any]] = []
    malformed: Counter[str] = Counter()
    distributed = False
    for m in rec:
        counts[m.kind] = counts.get(m.kind, 0) + 1
        msg = decode_recorded(m, malformed)  # what the coordinator dropped as misaddressed is dropped here too
        if isinstance(msg, RobotState):
            poses.setdefault(msg.step, {}).setdefault(msg.robot_id, msg.pose)
        elif isinstance(msg, Targets | Coverage):  # a distributed run's J is its monitor's
            J.setdefault(msg.step, msg.J)
        elif isinstance(msg, Decision):
            distributed = True
        elif isinstance(msg, Event) and msg.kind == "done" and msg.source == "coordinator":
            try:
                dropped = json.loads(msg.detail).get("dropped", {})
            except (ValueError, AttributeError):
                dropped = {}
        elif isinstance(msg, Event) and msg.kind in ("lost", "stale", "joined") and msg.source == "coordinator":
            faults.append({"event": msg.kind, "robot": msg.robot_id, "step": msg.step})
    if distributed and set(poses) - set(J):
        J.update(_coverage_from_states(path, scenario, set(poses) - set(J)))  # the monitor died: measure it here
    steps = sorted(J)
    positions = [[list(poses.get(k, {}).get(i, (float("nan"), float("nan")))) for i in ids] for k in steps]
    world = scenario.world()
    noisy = scenario.sensor.pose_noise > 0 or scenario.sensor.range_noise > 0
    J_list = [J[k] for k in steps]
    J_true = [true_coverage(world, np.array(p), scenario.ranges) for p in positions] if noisy else J_list
    return {
        **run_summary(scenario, J=J_list, J_true=J_true, positions=positions),
        "messages": counts,
        "dropped": dropped,  # by the coordinator, by reason
        "malformed_recorded": dict(malformed),  # undecodable messages in the recording, by reason
        "faults": faults,
        "recording_complete": rec.complete,
    }


def _coverage_from_states(path: Path, scenario: Scenario, steps: set[int]) -> dict[int, float]:
    """J of ``steps`` from the recorded states (team order), as the monitor of a distributed run measures it."""
    from logs.reader import stream_recording
    from logs.replay import decode_recorded
    from swarm.domain.geometry import coverage

    states: dict[int, dict[str, RobotState]] = {}
    for m in stream_recording(path):
        msg = decode_recorded(m, Counter())
        if isinstance(msg, RobotState) and msg.step in steps:
            states.setdefault(msg.step, {}).setdefault(msg.robot_id, msg)
    area = scenario.mission().free_area
    J = {}
    for k, have in states.items():
        team = [have[rid] for rid in scenario.ids if rid in have]
        J[k] = coverage([s.polygon for s in team], area, [s.pose for s in team])
    return J
