"""Replay of a recording: the decoded run, its summary, and re-publishing on the bus.

``parse_run`` decodes a recording into states, targets and events per step;
``publish`` puts every recorded message back on the bus under its key, at the
recorded pace. Re-deriving the decisions (``swarm replay --check``) needs the
coordinator, so it lives in the face: :mod:`swarm.app.verify`.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from logs.reader import Recorded, Recording, RecordingStream
from swarm.domain.errors import LogError, ProtocolError, ScenarioError
from swarm.domain.scenario import Scenario, parse_scenario
from transport import keys
from transport.bus import Bus, key_matches
from transport.messages import Coverage, Decision, Event, Message, RobotState, Targets, decode

__all__ = ["RecordedProgress", "RunLog", "drops_in_words", "parse_run", "progress_of", "publish", "scenario_of", "summarize"]


def scenario_of(rec: Recording | RecordingStream) -> Scenario:
    """The scenario stored in the recording's metadata, with the run's overrides applied."""
    meta = rec.metadata
    if "scenario" not in meta or "toml" not in meta["scenario"]:
        raise LogError(f"{rec.path}: no scenario in the metadata (was it recorded with a scenario?)")
    run = meta.get("run", {})
    try:
        sc = parse_scenario(meta["scenario"]["toml"], source=f"{rec.path} (metadata)")
        return sc.replace(
            seed=int(run["seed"]) if "seed" in run else None,
            algorithm=run.get("algorithm"),
            iterations=int(run["iterations"]) if "iterations" in run else None,
        )
    except (ScenarioError, ValueError) as exc:
        raise LogError(f"{rec.path}: the recorded scenario does not load: {exc}") from exc


@dataclass
class RunLog:
    """The decoded content of a run's recording, per step."""

    states: dict[int, dict[str, RobotState]] = field(default_factory=dict)
    targets: dict[int, Targets] = field(default_factory=dict)  # the first recorded for each step
    repeated_targets: dict[int, list[Targets]] = field(default_factory=dict)  # later ones for a step (a resend, a resume, a spoof)
    events: list[Event] = field(default_factory=list)
    decisions: dict[str, dict[int, Decision]] = field(default_factory=dict)  # distributed runs: per robot, per step, the first recorded
    coverage: dict[int, Coverage] = field(default_factory=dict)  # distributed runs: the monitor's J, the first recorded per step
    malformed: Counter[str] = field(default_factory=Counter)
    duplicates: int = 0

    @property
    def steps(self) -> list[int]:
        return sorted(self.targets)


def misaddressed(m: Recorded, msg: object) -> str | None:
    """``"spoofed_key"`` if ``msg`` is not what the key it was recorded on may carry, else None.

    The key is the sender (access control binds keys to certificates): a state
    only on its own robot's state key, targets only on the targets key, an
    event only on its source's event key. What the coordinator dropped as
    such is not the run's, here either.
    """
    if isinstance(msg, RobotState):
        ok = keys.parse_robot_state(m.topic) == msg.robot_id
    elif isinstance(msg, Targets):
        ok = m.kind == "targets"
    elif isinstance(msg, Decision):
        ok = keys.parse_decision(m.topic) == msg.robot_id
    elif isinstance(msg, Coverage):
        ok = m.kind == "coverage"
    elif isinstance(msg, Event):
        ok = keys.parse_event(m.topic) == msg.source
    else:
        ok = True
    return None if ok else "spoofed_key"


def decode_recorded(m: Recorded, malformed: Counter[str]) -> Message | None:
    """The message of a recorded state, targets or event record; None for anything else,
    and for what fails to decode or is on a key that may not carry it (counted in
    ``malformed`` by reason)."""
    if m.kind in ("liveliness", "raw"):
        return None
    try:
        msg = decode(m.data)
    except ProtocolError as exc:
        malformed[exc.reason] += 1
        return None
    if (why := misaddressed(m, msg)) is not None:
        malformed[why] += 1
        return None
    return msg


def parse_run(rec: Recording | RecordingStream) -> RunLog:
    log = RunLog()
    for m in rec:
        msg = decode_recorded(m, log.malformed)
        if isinstance(msg, RobotState):
            step = log.states.setdefault(msg.step, {})
            if msg.robot_id in step:
                log.duplicates += 1
            else:
                step[msg.robot_id] = msg
        elif isinstance(msg, Targets):
            if msg.step in log.targets:
                log.duplicates += 1
                log.repeated_targets.setdefault(msg.step, []).append(msg)
            else:
                log.targets[msg.step] = msg
        elif isinstance(msg, Event):
            log.events.append(msg)
        elif isinstance(msg, Decision):
            mine = log.decisions.setdefault(msg.robot_id, {})
            if msg.step in mine:
                log.duplicates += 1
            else:
                mine[msg.step] = msg
        elif isinstance(msg, Coverage):
            if msg.step in log.coverage:
                log.duplicates += 1
            else:
                log.coverage[msg.step] = msg
    return log


@dataclass(frozen=True)
class RecordedProgress:
    """How far a (possibly live) recording has got: what a coordinator resuming from it needs first."""

    next_step: int  # the first step with no targets recorded (steps 0 .. next_step - 1 all have some)
    final: bool  # the targets of step next_step - 1 were the run's last
    withdrawn: Counter[str]  # liveliness tokens recorded as gone, per key


def progress_of(rec: Recording | RecordingStream) -> RecordedProgress:
    """One pass over a recording: its first step without targets, and the tokens seen withdrawn.

    Steps count from 0 without a gap, the first targets recorded for a step
    being the ones that count, as in :func:`parse_run`; a stray targets message
    for a far step does not move ``next_step``.
    """
    final: dict[int, bool] = {}
    withdrawn: Counter[str] = Counter()
    for m in rec:
        if m.kind == "liveliness":
            if _liveliness_alive(m.data) is False:
                withdrawn[m.topic] += 1
        elif m.kind == "targets":
            try:
                t = Targets.from_msgpack(m.data)
            except ProtocolError:
                continue
            final.setdefault(t.step, t.final)
    k = 0
    while k in final:
        k += 1
    return RecordedProgress(next_step=k, final=k > 0 and final[k - 1], withdrawn=withdrawn)


def summarize(rec: Recording | RecordingStream) -> dict[str, Any]:
    """What a person wants to know about a recording, as a dict (printed by ``swarm replay``).

    One pass over the messages, keeping per step only what the summary needs
    (the first J, each robot's first pose): a stream from
    :func:`logs.reader.stream_recording` never holds the recording in memory.
    """
    t = _Tally()
    for m in rec:
        t.add(m)
    out: dict[str, Any] = {"file": str(rec.path), "complete": rec.complete, "messages": t.messages}
    if not rec.complete:
        out["recovered"] = f"recording cut short: recovered {t.messages} messages ({rec.bytes_read} bytes) up to the last whole record"
    try:
        sc = scenario_of(rec)
        out["scenario"] = sc.name
        out["algorithm"] = sc.optimizer.algorithm
        out["seed"] = sc.seed
        out["team"] = [{"id": r.id, "range": r.range} for r in sc.robots]
    except LogError as exc:
        out["scenario"] = f"unknown ({exc})"
    if t.distributed:
        out["distributed"] = True
    steps = sorted(t.J)
    out["steps"] = len(steps)
    if steps:
        J = [t.J[k] for k in steps]
        best = int(np.argmax(J))
        out["J"] = {"first": J[0], "best": J[best], "best_step": steps[best], "last": J[-1]}
    dist: dict[str, float] = {}
    last: dict[str, tuple[float, float]] = {}
    for k in sorted(t.poses):
        for rid, pose in t.poses[k].items():
            if rid in last:
                dist[rid] = dist.get(rid, 0.0) + float(np.hypot(pose[0] - last[rid][0], pose[1] - last[rid][1]))
            else:
                dist.setdefault(rid, 0.0)
            last[rid] = pose
    out["distance_m"] = {rid: round(d, 3) for rid, d in sorted(dist.items())}
    out["channels"] = dict(sorted((topic, c["count"]) for topic, c in t.per_topic.items()))
    out.update(_file_facts(rec, t))
    out["dropped"] = {"malformed": dict(t.malformed), "duplicates": t.duplicates}
    if t.done_detail:
        try:
            out["dropped"]["coordinator"] = json.loads(t.done_detail).get("dropped", {})
        except (ValueError, AttributeError):
            out["dropped"]["coordinator"] = t.done_detail
    out["lost"] = [{"robot": ev.robot_id, "step": ev.step} for ev in t.faults if ev.kind == "lost"]
    out["faults"] = [{"event": ev.kind, "robot": ev.robot_id, "step": ev.step} for ev in t.faults]
    return out


class _Tally:
    """What :func:`summarize` keeps of the messages, added one at a time (as :func:`parse_run` counts them)."""

    def __init__(self) -> None:
        self.messages = 0
        self.first_ns = self.last_ns = 0
        self.per_topic: dict[str, dict[str, Any]] = {}  # topic -> count, type, first and last log time
        self.J: dict[int, float] = {}  # step -> J of the first targets recorded for it
        self.poses: dict[int, dict[str, tuple[float, float]]] = {}  # step -> robot -> first pose recorded
        self.malformed: Counter[str] = Counter()
        self.duplicates = 0
        self.done_detail = ""  # of the coordinator's last "done" event
        self.faults: list[Event] = []  # the coordinator's lost, stale and joined events, in order
        self.distributed = False  # robots' own decisions recorded

    def add(self, m: Recorded) -> None:
        if not self.messages:
            self.first_ns = m.log_time
        self.messages += 1
        self.last_ns = m.log_time
        c = self.per_topic.setdefault(m.topic, {"count": 0, "type": m.kind, "first": m.log_time, "last": m.log_time})
        c["count"] += 1
        c["last"] = m.log_time
        msg = decode_recorded(m, self.malformed)
        if isinstance(msg, RobotState):
            step = self.poses.setdefault(msg.step, {})
            if msg.robot_id in step:
                self.duplicates += 1
            else:
                step[msg.robot_id] = msg.pose
        elif isinstance(msg, Targets | Coverage):  # a distributed run's J is the monitor's
            if msg.step in self.J:
                self.duplicates += 1
            else:
                self.J[msg.step] = msg.J
        elif isinstance(msg, Decision):
            self.distributed = True
        elif isinstance(msg, Event) and msg.source == "coordinator":
            if msg.kind == "done" and msg.detail:
                self.done_detail = msg.detail
            elif msg.kind in ("lost", "stale", "joined"):
                self.faults.append(msg)


def _file_facts(rec: Recording | RecordingStream, t: _Tally) -> dict[str, Any]:
    """Size, time span, per-channel counts and rates, and chunking, as ``mcap info`` shows them."""
    facts: dict[str, Any] = {"size_bytes": rec.path.stat().st_size if rec.path.exists() else rec.bytes_read}
    if t.messages:
        facts["start_ns"], facts["end_ns"] = t.first_ns, t.last_ns
        facts["duration_s"] = round((t.last_ns - t.first_ns) / 1e9, 6)
    span = max(1e-9, facts.get("duration_s", 0.0))
    facts["channel_info"] = {
        topic: {"count": c["count"], "type": c["type"], "rate_hz": round(c["count"] / span, 3) if c["count"] > 1 else 0.0}
        for topic, c in sorted(t.per_topic.items())
    }
    if rec.complete:
        from mcap.reader import make_reader

        try:
            with open(rec.path, "rb") as f:
                summary = make_reader(f).get_summary()
        except Exception:  # the reader's own view of the index; the facts above do without it
            summary = None
        if summary is not None and summary.chunk_indexes:
            idx = summary.chunk_indexes
            facts["chunks"] = len(idx)
            facts["compression"] = sorted({c.compression or "none" for c in idx})
            facts["compressed_bytes"] = sum(c.compressed_size for c in idx)
            facts["uncompressed_bytes"] = sum(c.uncompressed_size for c in idx)
    return facts


def drops_in_words(dropped: dict[str, Any]) -> str:
    """``{"malformed": {"garbage": 1}, "duplicates": 2, "coordinator": {"late": 3}}`` as a sentence."""
    parts: list[str] = []
    for tag, n in sorted(dropped.get("malformed", {}).items()):
        parts.append(f"{n} malformed ({str(tag).replace('_', ' ')}) in the file")
    if dropped.get("duplicates"):
        parts.append(f"{dropped['duplicates']} duplicate states in the file")
    coord = dropped.get("coordinator")
    if isinstance(coord, dict):
        for tag, n in sorted(coord.items()):
            what = str(tag).replace("malformed:", "malformed (").replace("_", " ")
            what = what + ")" if what.startswith("malformed (") else what
            parts.append(f"{n} {what} at the coordinator")
    elif coord:
        parts.append(f"at the coordinator: {coord}")
    return "; ".join(parts) if parts else "none"


def publish(
    rec: Recording,
    bus: Bus,
    *,
    rate: float = 1.0,
    topics: Sequence[str] = (),
    start_s: float | None = None,
    end_s: float | None = None,
    run_id: str | None = None,
    sleep: Callable[[float], None] = time.sleep,
    liveliness: dict[str, int] | None = None,
    hold: Callable[[], None] | None = None,
) -> int:
    """Re-publish recorded messages in file order; returns how many messages were sent.

    rate: 1 = the recorded pace, 2 = twice as fast, 0 = as fast as possible.
    topics: key expressions to keep (default: all).
    start_s/end_s: window in seconds from the first message.
    run_id: replace the run id (second key chunk) so the replay runs in its own namespace.
    liveliness: if given, counts the liveliness changes put back (``"up"``, ``"down"``).
    hold: called after the last message, while the replayed tokens are still
    declared: a receiver that stops once every robot alive said "done" (the
    recorder's ``--until-done``) would otherwise see a token go before that
    robot's "done" arrived (tokens and messages are not ordered against each
    other) and stop without it.

    Recorded liveliness changes come back as liveliness tokens declared and
    undeclared at their recorded times (all still declared are undeclared at
    the end), except the recorder's own: the replay has its own recorder, or none.
    """
    msgs: list[Recorded] = list(rec.messages)
    if not msgs:
        return 0
    t0 = msgs[0].log_time
    sent = 0
    counts = liveliness if liveliness is not None else {}
    counts.setdefault("up", 0)
    counts.setdefault("down", 0)
    tokens: dict[str, Any] = {}
    wall0 = time.monotonic()
    try:
        for m in msgs:
            rel = (m.log_time - t0) / 1e9
            if start_s is not None and rel < start_s:
                continue
            if end_s is not None and rel > end_s:
                break
            if topics and not any(key_matches(t, m.topic) for t in topics):
                continue
            if rate > 0:
                due = (rel - (start_s or 0.0)) / rate
                ahead = due - (time.monotonic() - wall0)
                if ahead > 0:
                    sleep(ahead)
            key = m.topic
            if run_id:
                parts = key.split("/")
                key = "/".join([parts[0], run_id, *parts[2:]])
            if m.kind == "liveliness":
                _replay_liveliness(bus, key, m.data, tokens, counts)
                continue
            bus.publish(key, m.data)
            sent += 1
        if hold is not None:
            hold()
    finally:
        for token in tokens.values():
            token.close()
    return sent


def _replay_liveliness(bus: Bus, key: str, data: bytes, tokens: dict[str, Any], counts: dict[str, int]) -> None:
    parsed = keys.parse_alive(key)
    if parsed is None or parsed[0] == "recorder":
        return
    alive = _liveliness_alive(data)
    if alive is None:
        return  # a damaged liveliness record: nothing to put back
    if alive and key not in tokens:
        tokens[key] = bus.declare_token(key)
        counts["up"] += 1
    elif not alive and key in tokens:
        tokens.pop(key).close()
        counts["down"] += 1


def _liveliness_alive(data: bytes) -> bool | None:
    """Whether a recorded liveliness change is a token appearing; None if the record is damaged."""
    try:
        return bool(msgpack.unpackb(data).get("alive"))
    except (ValueError, TypeError, AttributeError, msgpack.UnpackException):
        return None
