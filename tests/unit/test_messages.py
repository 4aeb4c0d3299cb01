"""Wire messages: every type round-trips bit for bit; bad bytes are rejected by reason."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np
import pytest

from swarm.domain.errors import ProtocolError, SwarmError
from transport.messages import (
    EVENT_KINDS,
    MAX_MESSAGE_BYTES,
    MAX_POLYGON_VERTICES,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Coverage,
    Decision,
    Event,
    RobotState,
    Targets,
    decode,
)

# Awkward floats on purpose: none is exactly representable in few digits, one is
# subnormal, one is negative zero, so any lossy step (float32, text) shows.
STATE = RobotState(
    robot_id="r1",
    step=41,
    pose=(0.1 + 0.2, 1.0 / 3.0),
    polygon=np.array([[0.0, -0.0], [7.25, 1e-310], [2.0 / 3.0, math.pi]]),
    t_ns=1_765_432_109_876_543_210,
)
TARGETS = Targets(
    step=41,
    robot_ids=("r1", "scout-2", "mast_3"),
    targets=np.array([[1.0 / 3.0, 2.0 / 3.0], [-5.25, 1e5], [math.e, -math.tau]]),
    J=0.123456789012345678,
    final=False,
    t_ns=17,
)

DECISION = Decision(robot_id="r2", step=41, target=(1.0 / 3.0, -math.e), J=1e-310, used=(("r1", 41), ("r3", 40)), lag=1, t_ns=5)
COVERAGE = Coverage(step=41, robot_ids=("r1", "r2", "r3"), J=0.1 + 0.2, final=False, t_ns=6)

SAMPLES: list[Any] = [
    STATE,
    RobotState(robot_id="r2", step=0, pose=(12.5, -3.0), polygon=np.empty((0, 2)), t_ns=0),  # sees nothing
    TARGETS,
    Targets(step=299, robot_ids=("a",), targets=np.array([[0.5, 0.25]]), J=1, final=True, t_ns=0),
    *[Event(kind=k, source="coordinator", robot_id="r2", step=3, detail=f"{k}: ünïcødé ✓", t_ns=99) for k in EVENT_KINDS],
    Event(kind="ready", source="r1"),
    DECISION,
    Decision(robot_id="r1", step=0, target=(0.0, -0.0), J=0, lag=0),  # heard nobody
    COVERAGE,
    Coverage(step=299, robot_ids=(), J=0.0, final=True),
]


def _id(msg: object) -> str:
    return f"{type(msg).__name__}-{getattr(msg, 'kind', getattr(msg, 'step', ''))}"


def test_samples_cover_every_message_type() -> None:
    assert {type(m) for m in SAMPLES} == set(MESSAGE_TYPES.values())
    assert {m.kind for m in SAMPLES if isinstance(m, Event)} == set(EVENT_KINDS)


@pytest.mark.parametrize("msg", SAMPLES, ids=[_id(m) for m in SAMPLES])
def test_round_trip(msg: Any) -> None:
    data = msg.to_msgpack()
    back = type(msg).from_msgpack(data)
    assert type(back) is type(msg)
    assert back == msg
    assert decode(data) == msg
    # Re-encoding gives the same bytes: every float survived as the same double.
    assert back.to_msgpack() == data
    assert msgpack.unpackb(data)["v"] == SCHEMA_VERSION


def test_equality_sees_array_contents() -> None:
    # Round-trip equality above would be empty if __eq__ ignored the arrays.
    moved = RobotState(STATE.robot_id, STATE.step, STATE.pose, STATE.polygon + 1e-12, STATE.t_ns)
    assert moved != STATE
    retargeted = Targets(TARGETS.step, TARGETS.robot_ids, TARGETS.targets * 2, TARGETS.J, TARGETS.final, TARGETS.t_ns)
    assert retargeted != TARGETS


# --- rejection --------------------------------------------------------------------

_DROP = object()


def _edit(msg: Any, **changes: Any) -> bytes:
    """``msg`` on the wire with fields replaced (or removed, with ``_DROP``)."""
    obj = msgpack.unpackb(msg.to_msgpack(), raw=False)
    for key, value in changes.items():
        if value is _DROP:
            del obj[key]
        else:
            obj[key] = value
    return msgpack.packb(obj, use_bin_type=True)


EVENT = Event(kind="lost", source="coordinator", robot_id="r3", step=12, detail="no state for 5 s")
NAN, INF = float("nan"), float("inf")
BIG_POLYGON = [0.5] * (2 * (MAX_POLYGON_VERTICES + 1))

Decoder = Callable[[bytes], object]

REJECT: list[tuple[str, Decoder, bytes, str]] = [
    # Not a message at all.
    ("reserved_byte", RobotState.from_msgpack, b"\xc1", "garbage"),
    ("text", Targets.from_msgpack, b"not msgpack at all", "garbage"),
    ("empty", Event.from_msgpack, b"", "garbage"),
    ("truncated", RobotState.from_msgpack, STATE.to_msgpack()[:-5], "garbage"),
    ("array_not_map", Targets.from_msgpack, msgpack.packb([1, 2, 3]), "garbage"),
    ("decode_garbage", decode, b"\xc1\xc1", "garbage"),
    # Schema version.
    ("version_2", RobotState.from_msgpack, _edit(STATE, v=2), "schema_version"),
    ("version_0", Targets.from_msgpack, _edit(TARGETS, v=0), "schema_version"),
    ("version_as_text", Event.from_msgpack, _edit(EVENT, v="1"), "schema_version"),
    ("version_missing", decode, _edit(STATE, v=_DROP), "schema_version"),
    # Non-finite numbers.
    ("nan_pose", RobotState.from_msgpack, _edit(STATE, pose=[NAN, 1.0]), "non_finite"),
    ("inf_polygon", RobotState.from_msgpack, _edit(STATE, polygon=[0.0, 0.0, 1.0, 0.0, INF, 1.0]), "non_finite"),
    ("minus_inf_target", Targets.from_msgpack, _edit(TARGETS, targets=[0.0, 0.0, -INF, 0.0, 1.0, 1.0]), "non_finite"),
    ("nan_J", Targets.from_msgpack, _edit(TARGETS, J=NAN), "non_finite"),
    ("negative_J", Targets.from_msgpack, _edit(TARGETS, J=-0.5), "out_of_range"),
    ("nan_decision_J", Decision.from_msgpack, _edit(DECISION, J=NAN), "non_finite"),
    ("negative_coverage_J", decode, _edit(COVERAGE, J=-1e-9), "out_of_range"),
    ("nan_decision_target", decode, _edit(DECISION, target=[NAN, 0.0]), "non_finite"),
    ("decision_target_of_three", Decision.from_msgpack, _edit(DECISION, target=[1.0, 2.0, 3.0]), "too_large"),
    ("used_not_pairs", Decision.from_msgpack, _edit(DECISION, used=[["r1", 4, 5]]), "bad_shape"),
    ("used_twice", Decision.from_msgpack, _edit(DECISION, used=[["r1", 4], ["r1", 5]]), "bad_id"),
    ("used_negative_step", Decision.from_msgpack, _edit(DECISION, used=[["r1", -1]]), "bad_step"),
    ("lag_huge", Decision.from_msgpack, _edit(DECISION, lag=1000), "out_of_range"),
    ("coverage_twice_a_robot", Coverage.from_msgpack, _edit(COVERAGE, robot_ids=["r1", "r1"]), "bad_id"),
    # Finite but absurd coordinates.
    ("huge_pose", RobotState.from_msgpack, _edit(STATE, pose=[1e7, 0.0]), "out_of_range"),
    ("huge_polygon_vertex", decode, _edit(STATE, polygon=[0.0, 0.0, 1.0, 0.0, 0.0, -1e300]), "out_of_range"),
    ("huge_target", Targets.from_msgpack, _edit(TARGETS, targets=[0.0, 0.0, 2e6, 0.0, 1.0, 1.0]), "out_of_range"),
    # Sizes.
    ("oversized_polygon", RobotState.from_msgpack, _edit(STATE, polygon=BIG_POLYGON), "too_large"),
    ("oversized_message", Event.from_msgpack, _edit(EVENT, detail="x" * MAX_MESSAGE_BYTES), "too_large"),
    ("oversized_message_decode", decode, _edit(EVENT, detail="x" * MAX_MESSAGE_BYTES), "too_large"),
    ("long_event_detail", Event.from_msgpack, _edit(EVENT, detail="x" * 5000), "too_large"),
    # Wrong message type.
    ("targets_as_state", RobotState.from_msgpack, TARGETS.to_msgpack(), "wrong_type"),
    ("state_as_event", Event.from_msgpack, STATE.to_msgpack(), "wrong_type"),
    ("misspelt_type", Targets.from_msgpack, _edit(TARGETS, type="target"), "wrong_type"),
    ("unknown_type_decode", decode, _edit(EVENT, type="heartbeat"), "wrong_type"),
    ("no_type_decode", decode, _edit(EVENT, type=_DROP), "wrong_type"),
    # Missing fields.
    ("missing_pose", RobotState.from_msgpack, _edit(STATE, pose=_DROP), "missing_field"),
    ("missing_polygon", RobotState.from_msgpack, _edit(STATE, polygon=_DROP), "missing_field"),
    ("missing_t_ns", RobotState.from_msgpack, _edit(STATE, t_ns=_DROP), "missing_field"),
    ("missing_J", Targets.from_msgpack, _edit(TARGETS, J=_DROP), "missing_field"),
    ("missing_final", decode, _edit(TARGETS, final=_DROP), "missing_field"),
    ("missing_kind", Event.from_msgpack, _edit(EVENT, kind=_DROP), "missing_field"),
    # Wrong field types and shapes.
    ("step_as_text", RobotState.from_msgpack, _edit(STATE, step="41"), "bad_type"),
    ("step_as_bool", Targets.from_msgpack, _edit(TARGETS, step=True), "bad_type"),
    ("J_as_bool", Targets.from_msgpack, _edit(TARGETS, J=True), "bad_type"),
    ("final_as_int", Targets.from_msgpack, _edit(TARGETS, final=1), "bad_type"),
    ("text_coordinate", RobotState.from_msgpack, _edit(STATE, polygon=[0.0, 0.0, 1.0, "0", 0.0, 1.0]), "bad_type"),
    ("odd_coordinate_count", RobotState.from_msgpack, _edit(STATE, polygon=[0.0, 0.0, 1.0, 0.0, 0.0]), "bad_shape"),
    ("two_vertex_polygon", RobotState.from_msgpack, _edit(STATE, polygon=[0.0, 0.0, 1.0, 0.0]), "bad_shape"),
    ("targets_for_too_few_robots", Targets.from_msgpack, _edit(TARGETS, targets=[0.0, 0.0, 1.0, 1.0]), "bad_shape"),
    ("empty_robot_id", RobotState.from_msgpack, _edit(STATE, robot_id=""), "bad_id"),
    ("duplicate_robot_ids", Targets.from_msgpack, _edit(TARGETS, robot_ids=["a", "b", "a"]), "bad_id"),
    ("negative_step", RobotState.from_msgpack, _edit(STATE, step=-1), "bad_step"),
    ("unknown_event_kind", Event.from_msgpack, _edit(EVENT, kind="exploded"), "bad_kind"),
]


@pytest.mark.parametrize(("decoder", "data", "reason"), [c[1:] for c in REJECT], ids=[c[0] for c in REJECT])
def test_decode_rejects(decoder: Decoder, data: bytes, reason: str) -> None:
    with pytest.raises(ProtocolError) as err:
        decoder(data)
    assert err.value.reason == reason
    assert str(err.value).startswith(f"{reason}: ")
    assert isinstance(err.value, SwarmError)


def test_edits_alone_are_not_rejected() -> None:
    # The rejection table relies on _edit; an identity edit must still decode.
    assert RobotState.from_msgpack(_edit(STATE)) == STATE
    assert Targets.from_msgpack(_edit(TARGETS, J=1)) == Targets(
        TARGETS.step, TARGETS.robot_ids, TARGETS.targets, 1.0, TARGETS.final, TARGETS.t_ns
    )
    assert Event.from_msgpack(_edit(EVENT, detail="x" * 4096)).detail == "x" * 4096
    big = _edit(STATE, polygon=[0.5, 0.25] * MAX_POLYGON_VERTICES)
    assert len(RobotState.from_msgpack(big).polygon) == MAX_POLYGON_VERTICES


def test_a_type_that_is_not_a_string_is_a_protocol_error() -> None:
    import msgpack

    from swarm.domain.errors import ProtocolError
    from transport.messages import decode

    for head in ({"type": ["event"]}, {"type": {"a": 1}}, {"type": 3}):
        with pytest.raises(ProtocolError) as err:
            decode(msgpack.packb(head))
        assert err.value.reason == "wrong_type"
