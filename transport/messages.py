"""Every message that crosses the bus, msgpack-encoded and validated on decode.

Each message is a frozen dataclass with ``to_msgpack()`` and
``from_msgpack(data)``. The wire form is a msgpack map carrying ``"v"`` (the
schema version) and ``"type"``; decoding checks types, finiteness, sizes and
the version, and raises :class:`ProtocolError` with a short reason tag so that
receivers can drop and count bad messages instead of crashing.

Floats travel as IEEE-754 doubles, so a value decodes bit-identical to what was
sent: the multi-process runtime reproduces the in-process simulator exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import msgpack
import numpy as np

from swarm.domain.errors import ProtocolError

__all__ = [
    "SCHEMA_VERSION",
    "MAX_MESSAGE_BYTES",
    "MAX_POLYGON_VERTICES",
    "MAX_ROBOTS",
    "RobotState",
    "Targets",
    "Event",
    "Decision",
    "Coverage",
    "Message",
    "EVENT_KINDS",
    "decode",
    "MESSAGE_TYPES",
    "JSON_SCHEMAS",
]

SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 1 << 20  # 1 MiB
MAX_POLYGON_VERTICES = 20_000
MAX_ROBOTS = 1024
MAX_ID_CHARS = 64
MAX_COORD = 1e6  # metres; anything larger is nonsense or an attack
_NUMBER_TYPES = frozenset({float, int})
EVENT_KINDS = ("ready", "lost", "stale", "joined", "team", "waiting", "done", "error")


def _pack(payload: dict[str, Any]) -> bytes:
    return msgpack.packb(payload, use_bin_type=True)


def _unpack(data: bytes, expected: str) -> dict[str, Any]:
    if len(data) > MAX_MESSAGE_BYTES:
        raise ProtocolError("too_large", f"{len(data)} bytes exceeds the {MAX_MESSAGE_BYTES}-byte limit")
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, max_array_len=2 * MAX_POLYGON_VERTICES + 16)
    except Exception as exc:  # msgpack raises several unrelated types
        raise ProtocolError("garbage", f"not msgpack: {exc}") from exc
    if not isinstance(obj, dict):
        raise ProtocolError("garbage", f"expected a map, got {type(obj).__name__}")
    if obj.get("v") != SCHEMA_VERSION:
        raise ProtocolError("schema_version", f"schema version {obj.get('v')!r}, expected {SCHEMA_VERSION}")
    if obj.get("type") != expected:
        raise ProtocolError("wrong_type", f"message type {obj.get('type')!r}, expected {expected!r}")
    return obj


def _field(obj: dict[str, Any], key: str, kind: type | tuple[type, ...]) -> Any:
    if key not in obj:
        raise ProtocolError("missing_field", f"field {key!r} missing")
    v = obj[key]
    if isinstance(v, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        raise ProtocolError("bad_type", f"field {key!r}: expected {kind}, got bool")
    if not isinstance(v, kind):
        raise ProtocolError("bad_type", f"field {key!r}: expected {kind}, got {type(v).__name__}")
    return v


def _id(v: Any, key: str) -> str:
    if not isinstance(v, str) or not v or len(v) > MAX_ID_CHARS:
        raise ProtocolError("bad_id", f"field {key!r}: expected an id of 1..{MAX_ID_CHARS} characters, got {v!r}")
    return v


def _step(obj: dict[str, Any]) -> int:
    k = _field(obj, "step", int)
    if not 0 <= k < 1 << 40:
        raise ProtocolError("bad_step", f"step {k} out of range")
    return k


def _finite(x: float, key: str) -> float:
    if not math.isfinite(x):
        raise ProtocolError("non_finite", f"field {key!r}: {x!r}")
    if abs(x) > MAX_COORD:
        raise ProtocolError("out_of_range", f"field {key!r}: {x!r} beyond {MAX_COORD:g}")
    return x


def _points(v: Any, key: str, limit: int) -> np.ndarray:
    """A flat [x0, y0, x1, y1, ...] list as an (n, 2) array."""
    if not isinstance(v, list):
        raise ProtocolError("bad_type", f"field {key!r}: expected a flat list of coordinates")
    if len(v) % 2 or len(v) > 2 * limit:
        raise ProtocolError("too_large" if len(v) > 2 * limit else "bad_shape", f"field {key!r}: {len(v)} numbers")
    # msgpack decodes numbers to exactly float or int (bool is a type of its own): one
    # pass over the types in C instead of an isinstance per coordinate.
    if not set(map(type, v)) <= _NUMBER_TYPES:
        raise ProtocolError("bad_type", f"field {key!r}: non-numeric coordinate")
    arr = np.asarray(v, dtype=float).reshape(-1, 2)
    if not np.abs(arr).max(initial=0.0) <= MAX_COORD:  # one pass; False for NaN too
        if not np.all(np.isfinite(arr)):
            raise ProtocolError("non_finite", f"field {key!r}: NaN or infinite coordinate")
        raise ProtocolError("out_of_range", f"field {key!r}: coordinate beyond {MAX_COORD:g}")
    return arr


def _flat(arr: np.ndarray) -> list[float]:
    return np.asarray(arr, dtype=float).reshape(-1).tolist()  # type: ignore[no-any-return]


@dataclass(frozen=True, slots=True, eq=False)
class RobotState:
    """What a robot sensed at one step.

    pose: (2,) reported position, metres (world frame, with the robot's GPS noise).
    polygon: (n, 2) range-limited visibility polygon, metres, world frame.
    t_ns: sensing time, nanoseconds on the robot's clock.
    """

    TYPE: ClassVar[str] = "robot_state"
    robot_id: str
    step: int
    pose: tuple[float, float]
    polygon: np.ndarray
    t_ns: int

    def to_msgpack(self) -> bytes:
        return _pack(
            {
                "v": SCHEMA_VERSION,
                "type": self.TYPE,
                "robot_id": self.robot_id,
                "step": self.step,
                "pose": [float(self.pose[0]), float(self.pose[1])],
                "polygon": _flat(self.polygon),
                "t_ns": self.t_ns,
            }
        )

    @classmethod
    def from_msgpack(cls, data: bytes) -> RobotState:
        obj = _unpack(data, cls.TYPE)
        pose = _points(_field(obj, "pose", list), "pose", 1)
        if pose.shape != (1, 2):
            raise ProtocolError("bad_shape", "field 'pose': expected [x, y]")
        polygon = _points(_field(obj, "polygon", list), "polygon", MAX_POLYGON_VERTICES)
        if 0 < len(polygon) < 3:
            raise ProtocolError("bad_shape", f"field 'polygon': {len(polygon)} vertices (need 0 or >= 3)")
        return cls(
            robot_id=_id(obj.get("robot_id"), "robot_id"),
            step=_step(obj),
            pose=(float(pose[0, 0]), float(pose[0, 1])),
            polygon=polygon,
            t_ns=_field(obj, "t_ns", int),
        )

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, RobotState)
            and (self.robot_id, self.step, self.pose, self.t_ns) == (other.robot_id, other.step, other.pose, other.t_ns)
            and np.array_equal(self.polygon, other.polygon)
        )


@dataclass(frozen=True, slots=True, eq=False)
class Targets:
    """The coordinator's decision at one step.

    robot_ids: the team, in order; targets: (M, 2) positions to move to, metres;
    J: coverage measured at this step from the robots' reports.
    final: True on the last step; robots stop after it.
    """

    TYPE: ClassVar[str] = "targets"
    step: int
    robot_ids: tuple[str, ...]
    targets: np.ndarray
    J: float
    final: bool = False
    t_ns: int = 0

    def to_msgpack(self) -> bytes:
        return _pack(
            {
                "v": SCHEMA_VERSION,
                "type": self.TYPE,
                "step": self.step,
                "robot_ids": list(self.robot_ids),
                "targets": _flat(self.targets),
                "J": float(self.J),
                "final": self.final,
                "t_ns": self.t_ns,
            }
        )

    @classmethod
    def from_msgpack(cls, data: bytes) -> Targets:
        obj = _unpack(data, cls.TYPE)
        ids = _field(obj, "robot_ids", list)
        if len(ids) > MAX_ROBOTS:
            raise ProtocolError("too_large", f"{len(ids)} robots exceeds {MAX_ROBOTS}")
        ids = tuple(_id(i, "robot_ids") for i in ids)
        if len(set(ids)) != len(ids):
            raise ProtocolError("bad_id", "duplicate robot id in 'robot_ids'")
        targets = _points(_field(obj, "targets", list), "targets", MAX_ROBOTS)
        if len(targets) != len(ids):
            raise ProtocolError("bad_shape", f"{len(targets)} targets for {len(ids)} robots")
        return cls(
            step=_step(obj),
            robot_ids=ids,
            targets=targets,
            J=_fraction(obj),
            final=_field(obj, "final", bool),
            t_ns=_field(obj, "t_ns", int),
        )

    def target_for(self, robot_id: str) -> np.ndarray | None:
        """(2,) target of one robot, or None if it is not in this step's team."""
        try:
            return self.targets[self.robot_ids.index(robot_id)]
        except ValueError:
            return None

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Targets)
            and (self.step, self.robot_ids, self.J, self.final, self.t_ns)
            == (other.step, other.robot_ids, other.J, other.final, other.t_ns)
            and np.array_equal(self.targets, other.targets)
        )


@dataclass(frozen=True, slots=True)
class Event:
    """A lifecycle event: a process is ready, a robot was lost, the run is done.

    kind: one of EVENT_KINDS; source: who says it ("coordinator", a robot id,
    "recorder", "launcher"); robot_id: whom it is about (may equal source);
    step: the step it happened at (-1 if none); detail: free text.
    """

    TYPE: ClassVar[str] = "event"
    kind: str
    source: str
    robot_id: str = ""
    step: int = -1
    detail: str = ""
    t_ns: int = 0

    def to_msgpack(self) -> bytes:
        return _pack(
            {
                "v": SCHEMA_VERSION,
                "type": self.TYPE,
                "kind": self.kind,
                "source": self.source,
                "robot_id": self.robot_id,
                "step": self.step,
                "detail": self.detail,
                "t_ns": self.t_ns,
            }
        )

    @classmethod
    def from_msgpack(cls, data: bytes) -> Event:
        obj = _unpack(data, cls.TYPE)
        kind = _field(obj, "kind", str)
        if kind not in EVENT_KINDS:
            raise ProtocolError("bad_kind", f"event kind {kind!r} not one of {EVENT_KINDS}")
        step = _field(obj, "step", int)
        detail = _field(obj, "detail", str)
        robot_id = _field(obj, "robot_id", str)
        if len(detail) > 4096 or len(robot_id) > MAX_ID_CHARS:
            raise ProtocolError("too_large", "event text too long")
        return cls(
            kind=kind,
            source=_id(obj.get("source"), "source"),
            robot_id=robot_id,
            step=step,
            detail=detail,
            t_ns=_field(obj, "t_ns", int),
        )


@dataclass(frozen=True, slots=True, eq=False)
class Decision:
    """A robot's own decision in a distributed run, with the inputs it was made from.

    target: (2,) where the robot chose to go after ``step``, metres; J: the
    coverage estimate it optimised (its own polygon's share of the area that
    no neighbour it used sees). used: the neighbour states it used, as
    (robot id, step) pairs, so a replay can re-derive the decision from the
    recording whatever the interleaving was. lag: the most steps a used state
    could trail this one (0: lockstep), which sets the room kept around them.
    """

    TYPE: ClassVar[str] = "decision"
    robot_id: str
    step: int
    target: tuple[float, float]
    J: float
    used: tuple[tuple[str, int], ...] = ()
    lag: int = 1
    t_ns: int = 0

    def to_msgpack(self) -> bytes:
        return _pack(
            {
                "v": SCHEMA_VERSION,
                "type": self.TYPE,
                "robot_id": self.robot_id,
                "step": self.step,
                "target": [float(self.target[0]), float(self.target[1])],
                "J": float(self.J),
                "used": [[rid, k] for rid, k in self.used],
                "lag": self.lag,
                "t_ns": self.t_ns,
            }
        )

    @classmethod
    def from_msgpack(cls, data: bytes) -> Decision:
        obj = _unpack(data, cls.TYPE)
        target = _points(_field(obj, "target", list), "target", 1)
        if target.shape != (1, 2):
            raise ProtocolError("bad_shape", "field 'target': expected [x, y]")
        used_raw = _field(obj, "used", list)
        if len(used_raw) > MAX_ROBOTS:
            raise ProtocolError("too_large", f"{len(used_raw)} neighbours used exceeds {MAX_ROBOTS}")
        used: list[tuple[str, int]] = []
        for u in used_raw:
            if not isinstance(u, list) or len(u) != 2:
                raise ProtocolError("bad_shape", "field 'used': expected [robot id, step] pairs")
            used.append((_id(u[0], "used"), _step({"step": u[1]})))
        if len({rid for rid, _ in used}) != len(used):
            raise ProtocolError("bad_id", "duplicate robot id in 'used'")
        lag = _field(obj, "lag", int)
        if not 0 <= lag <= 64:
            raise ProtocolError("out_of_range", f"field 'lag': {lag} not in 0..64")
        return cls(
            robot_id=_id(obj.get("robot_id"), "robot_id"),
            step=_step(obj),
            target=(float(target[0, 0]), float(target[0, 1])),
            J=_fraction(obj),
            used=tuple(used),
            lag=lag,
            t_ns=_field(obj, "t_ns", int),
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Decision) and (self.robot_id, self.step, self.target, self.J, self.used, self.lag, self.t_ns) == (
            other.robot_id, other.step, other.target, other.J, other.used, other.lag, other.t_ns
        )  # fmt: skip


@dataclass(frozen=True, slots=True)
class Coverage:
    """The team's J at one step of a distributed run, as the monitor measured it.

    J: coverage of the union of the step's polygons of ``robot_ids`` (team
    order), a fraction of the free area. The monitor decides nothing; this is
    for the log, the summary and the viewer.
    """

    TYPE: ClassVar[str] = "coverage"
    step: int
    robot_ids: tuple[str, ...]
    J: float
    final: bool = False
    t_ns: int = 0

    def to_msgpack(self) -> bytes:
        return _pack(
            {"v": SCHEMA_VERSION, "type": self.TYPE, "step": self.step, "robot_ids": list(self.robot_ids), "J": float(self.J), "final": self.final, "t_ns": self.t_ns}
        )

    @classmethod
    def from_msgpack(cls, data: bytes) -> Coverage:
        obj = _unpack(data, cls.TYPE)
        ids = _field(obj, "robot_ids", list)
        if len(ids) > MAX_ROBOTS:
            raise ProtocolError("too_large", f"{len(ids)} robots exceeds {MAX_ROBOTS}")
        ids = tuple(_id(i, "robot_ids") for i in ids)
        if len(set(ids)) != len(ids):
            raise ProtocolError("bad_id", "duplicate robot id in 'robot_ids'")
        return cls(step=_step(obj), robot_ids=ids, J=_fraction(obj), final=_field(obj, "final", bool), t_ns=_field(obj, "t_ns", int))


def _fraction(obj: dict[str, Any]) -> float:
    J = _field(obj, "J", (float, int))
    if not math.isfinite(J):
        raise ProtocolError("non_finite", f"field 'J': {J!r}")
    if J < 0.0:
        raise ProtocolError("out_of_range", f"field 'J': {J!r} is negative (a fraction of the area)")
    return float(J)


Message = RobotState | Targets | Event | Decision | Coverage

MESSAGE_TYPES: dict[str, type[Message]] = {
    RobotState.TYPE: RobotState,
    Targets.TYPE: Targets,
    Event.TYPE: Event,
    Decision.TYPE: Decision,
    Coverage.TYPE: Coverage,
}


def decode(data: bytes) -> Message:
    """Decode any message by its ``type`` field."""
    try:
        head = msgpack.unpackb(data, raw=False) if len(data) <= MAX_MESSAGE_BYTES else None
    except Exception as exc:
        raise ProtocolError("garbage", f"not msgpack: {exc}") from exc
    if head is None:
        raise ProtocolError("too_large", f"{len(data)} bytes")
    kind = head.get("type") if isinstance(head, dict) else None
    if not isinstance(kind, str) or kind not in MESSAGE_TYPES:  # a list or a map as the type is not hashable
        raise ProtocolError("wrong_type", f"unknown message type {kind!r}")
    return MESSAGE_TYPES[kind].from_msgpack(data)


def _schema(title: str, props: dict[str, Any]) -> dict[str, Any]:
    base = {"v": {"type": "integer", "const": SCHEMA_VERSION}, "type": {"type": "string"}}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": {**base, **props},
        "required": sorted({*base, *props}),
    }


_FLAT = {"type": "array", "items": {"type": "number"}, "description": "flat [x0, y0, x1, y1, ...], metres"}

#: JSON Schemas (draft 2020-12) of the msgpack maps, registered in MCAP per channel.
JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    RobotState.TYPE: _schema(
        "swarm.RobotState",
        {
            "robot_id": {"type": "string"},
            "step": {"type": "integer"},
            "pose": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
            "polygon": _FLAT,
            "t_ns": {"type": "integer"},
        },
    ),
    Targets.TYPE: _schema(
        "swarm.Targets",
        {
            "step": {"type": "integer"},
            "robot_ids": {"type": "array", "items": {"type": "string"}},
            "targets": _FLAT,
            "J": {"type": "number"},
            "final": {"type": "boolean"},
            "t_ns": {"type": "integer"},
        },
    ),
    Event.TYPE: _schema(
        "swarm.Event",
        {
            "kind": {"type": "string", "enum": list(EVENT_KINDS)},
            "source": {"type": "string"},
            "robot_id": {"type": "string"},
            "step": {"type": "integer"},
            "detail": {"type": "string"},
            "t_ns": {"type": "integer"},
        },
    ),
    Decision.TYPE: _schema(
        "swarm.Decision",
        {
            "robot_id": {"type": "string"},
            "step": {"type": "integer"},
            "target": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
            "J": {"type": "number"},
            "used": {"type": "array", "items": {"type": "array", "prefixItems": [{"type": "string"}, {"type": "integer"}], "minItems": 2, "maxItems": 2}},
            "lag": {"type": "integer"},
            "t_ns": {"type": "integer"},
        },
    ),
    Coverage.TYPE: _schema(
        "swarm.Coverage",
        {
            "step": {"type": "integer"},
            "robot_ids": {"type": "array", "items": {"type": "string"}},
            "J": {"type": "number"},
            "final": {"type": "boolean"},
            "t_ns": {"type": "integer"},
        },
    ),
}
