"""What a recorded run says about its cost: start-up timeline, failure diagnosis, per-step breakdown.

The breakdown replays the recording in this process and times each piece of a
step on the recorded inputs (decode, J, feasibility, observe + propose,
encode; each robot's sensing and codec), checking that the rebuilt optimizer
proposes the recorded targets bit for bit.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from bench.pingpong import percentile
from swarm.domain.scenario import Scenario

__all__ = ["timeline", "diagnose", "breakdown"]

# --- reading the recording ----------------------------------------------------------------


def _liveliness(rec: Any) -> list[tuple[int, str, bool]]:
    out = []
    for m in rec.messages:
        if m.kind == "liveliness":
            try:
                alive = bool(msgpack.unpackb(m.data).get("alive"))
            except Exception:
                continue
            out.append((m.log_time, m.topic.split("/alive/", 1)[-1], alive))
    return out


def timeline(mcap: Path, t_launch_ns: int) -> dict[str, Any]:
    """Start-up milestones in seconds after the launch, from the recorder's receive times."""
    from logs.reader import read_recording
    from transport.messages import Event, ProtocolError, decode

    rec = read_recording(mcap)
    s = lambda ns: round((ns - t_launch_ns) / 1e9, 3)  # noqa: E731
    live = _liveliness(rec)
    first_up: dict[str, int] = {}
    for t, who, up in live:
        if up and who.startswith("robot/"):
            first_up.setdefault(who, t)
    robot_up = list(first_up.values())  # each robot's first appearance (tokens may come and go)
    coord_up = [t for t, who, up in live if up and who == "coordinator"]
    ready: dict[str, int] = {}
    recorder_ready = None
    first_targets = None
    for m in rec.messages:
        if m.kind == "event":
            try:
                ev = decode(m.data)
            except ProtocolError:
                continue
            if isinstance(ev, Event) and ev.kind == "ready":
                if ev.source == "recorder":
                    recorder_ready = m.log_time
                else:
                    ready.setdefault(ev.source, m.log_time)
        elif m.kind == "targets" and first_targets is None:
            first_targets = m.log_time
    robots_ready = [t for who, t in ready.items() if who != "coordinator"]
    return {
        "recorder_ready_s": s(recorder_ready) if recorder_ready else None,
        "coordinator_token_s": s(min(coord_up)) if coord_up else None,
        "first_robot_token_s": s(min(robot_up)) if robot_up else None,
        "last_robot_token_s": s(max(robot_up)) if robot_up else None,
        "last_robot_ready_s": s(max(robots_ready)) if robots_ready else None,
        "coordinator_ready_s": s(ready["coordinator"]) if "coordinator" in ready else None,
        "first_targets_s": s(first_targets) if first_targets else None,
    }


def diagnose(mcap: Path, sc: Scenario, *, t_stop_ns: int | None = None) -> dict[str, Any]:
    """What the recorder saw of a failed start or run: who never appeared, who came and went."""
    from logs.reader import read_recording
    from transport.messages import Event, ProtocolError, RobotState, Targets, decode

    rec = read_recording(mcap)
    ids = list(sc.ids)
    live = _liveliness(rec)
    end = t_stop_ns or (rec.messages[-1].log_time + 1 if rec.messages else 0)
    seen = {who.split("/", 1)[-1] for t, who, up in live if up}
    losses = [(t, who) for t, who, up in live if not up and t < end]
    ready: set[str] = set()
    state0: set[str] = set()
    steps = 0
    errors = []
    for m in rec.messages:
        if m.kind in ("liveliness", "raw"):
            continue
        try:
            msg = decode(m.data)
        except ProtocolError:
            continue
        if isinstance(msg, Event):
            if msg.kind == "ready":
                ready.add(msg.source)
            elif msg.kind == "error":
                errors.append(f"{msg.source} at step {msg.step}: {msg.detail}")
        elif isinstance(msg, RobotState) and msg.step == 0:
            state0.add(msg.robot_id)
        elif isinstance(msg, Targets):
            steps = max(steps, msg.step + 1)
    lost_by = sorted({who for _, who in losses})
    up_at_stop: dict[str, bool] = {}
    for t, who, up in live:
        if t < end:
            up_at_stop[who] = up
    return {
        "robot_tokens_up_at_stop": sum(1 for who, up in up_at_stop.items() if up and who.startswith("robot/")),
        "coordinator_token_up_at_stop": up_at_stop.get("coordinator", False),
        "steps_decided": steps,
        "coordinator_token_seen": "coordinator" in seen,
        "coordinator_ready": "coordinator" in ready,
        "robots_never_alive": [r for r in ids if r not in seen],
        "robots_never_ready": [r for r in ids if r not in ready],
        "robots_without_step0_state": [r for r in ids if r not in state0],
        "token_losses_before_stop": len(losses),
        "tokens_lost": lost_by[:20] + ([f"... {len(lost_by) - 20} more"] if len(lost_by) > 20 else []),
        "errors": errors,
        "recording_complete": rec.complete,
    }


def breakdown(mcap: Path, sc: Scenario, *, cores: int | None = None, max_sense_calls: int = 2000) -> dict[str, Any]:
    """Where a recorded run's step time went (medians over steps, ms), and the bus hops it saw.

    The coordinator's pieces are replayed on every step; sensing on every
    ``sense_every``-th step so at most ``max_sense_calls`` polygons are computed.
    """
    from coordinator.core import CoordinatorCore
    from logs.reader import read_recording
    from logs.replay import parse_run
    from swarm.domain.feasibility import Feasibility
    from swarm.domain.geometry import coverage, visibility_polygon
    from transport.messages import ProtocolError, RobotState, Targets

    cores = cores or os.cpu_count() or 1
    rec = read_recording(mcap)
    log = parse_run(rec)
    steps = log.steps
    ids = list(sc.ids)
    raw: dict[tuple[int, str], bytes] = {}
    raw_targets: dict[int, bytes] = {}
    latency_us: list[float] = []
    state_bytes: list[int] = []
    targets_bytes: list[int] = []
    for m in rec.messages:
        try:
            if m.kind == "robot_state":
                st = RobotState.from_msgpack(m.data)
                raw.setdefault((st.step, st.robot_id), m.data)
                latency_us.append((m.log_time - m.publish_time) / 1e3)
                state_bytes.append(len(m.data))
            elif m.kind == "targets":
                raw_targets.setdefault(Targets.from_msgpack(m.data).step, m.data)
                targets_bytes.append(len(m.data))
        except ProtocolError:
            continue  # parse_run counts these; they are not part of a step
    period_ms = np.diff([log.targets[k].t_ns for k in steps]) / 1e6

    world, mission = sc.world(), sc.mission()
    ranges = dict(zip(ids, sc.ranges))
    opt = CoordinatorCore(mission).optimizer
    sense_every = max(1, math.ceil(len(steps) * len(ids) / max_sense_calls))
    pieces_ms: dict[str, list[float]] = {k: [] for k in ("decode", "union", "feasibility", "optimizer", "encode")}
    sense_sum: list[float] = []
    sense_max: list[float] = []
    work_sum: list[float] = []  # sensing plus the robot's own message codec
    work_max: list[float] = []
    verified = True
    clock = time.perf_counter_ns
    # The optimizer's state depends on every step before: its replay stops at the first step
    # the recording lacks a state (or targets) for; the other pieces go on over complete steps.
    missing = [(k, rid) for k in steps for rid in ids if (k, rid) not in raw]
    gaps = sorted(set(range(steps[-1] + 1)) - set(steps)) if steps else []  # steps without targets
    stop_at = min([k for k, _ in missing] + gaps[:1], default=None)
    replayed = 0
    for k in steps:
        if any((k, rid) not in raw for rid in ids):
            continue
        blobs = [raw[(k, rid)] for rid in ids]
        recorded = log.targets[k]
        t0 = clock()
        states = [RobotState.from_msgpack(b) for b in blobs]
        t1 = clock()
        polygons = [s.polygon for s in states]
        J = coverage(polygons, mission.free_area, [s.pose for s in states])
        t2 = clock()
        feas = Feasibility.for_mission(polygons, mission)
        t3 = clock()
        x_next = recorded.targets
        if stop_at is None or k < stop_at:
            x = np.array([s.pose for s in states], dtype=float)
            opt.observe(k, x, J)
            x_next = feas.limit(x, opt.propose(k, x, feas))
            pieces_ms["optimizer"].append((clock() - t3) / 1e6)
            verified = verified and J == recorded.J and bool(np.array_equal(x_next, recorded.targets))
            replayed += 1
        t4 = clock()
        Targets(step=k, robot_ids=tuple(ids), targets=x_next, J=J, final=k + 1 >= sc.optimizer.iterations, t_ns=0).to_msgpack()
        t5 = clock()
        for name, a, b in (("decode", t0, t1), ("union", t1, t2), ("feasibility", t2, t3), ("encode", t4, t5)):
            pieces_ms[name].append((b - a) / 1e6)
        if k % sense_every == 0:
            per_robot, work = [], []
            for s in states:
                a = clock()
                visibility_polygon(world, s.pose, ranges[s.robot_id])
                b = clock()
                s.to_msgpack()
                Targets.from_msgpack(raw_targets[k])
                c = clock()
                per_robot.append((b - a) / 1e6)
                work.append((c - a) / 1e6)
            sense_sum.append(sum(per_robot))
            sense_max.append(max(per_robot))
            work_sum.append(sum(work))
            work_max.append(max(work))
    # Medians over steps: robust to bursts from other work on the machine (sums of medians are
    # then a typical step, not the mean one).
    med = lambda v: percentile(v, 50) if len(v) else float("nan")  # noqa: E731
    coord = {k: med(v) for k, v in pieces_ms.items()}
    coordinator_ms = sum(coord.values())
    # Robots work in parallel, on at most `cores` CPUs at once.
    robots_ms = med([max(mx, sm / cores) for mx, sm in zip(work_max, work_sum)])
    wall_ms = med(period_ms)
    return {
        "steps": len(steps),
        "wall_ms_median": wall_ms,
        "wall_ms_mean": float(np.mean(period_ms)) if len(period_ms) else None,
        "wall_ms_p99": percentile(period_ms, 99) if len(period_ms) else None,
        "coordinator_ms": coord,
        "coordinator_total_ms": coordinator_ms,
        "sensing_sum_ms": med(sense_sum),
        "sensing_max_ms": med(sense_max),
        "sensing_every": sense_every,
        "robot_codec_sum_ms": med(work_sum) - med(sense_sum),
        "robots_critical_ms": robots_ms,
        "compute_critical_ms": coordinator_ms + robots_ms,
        "compute_serial_ms": coordinator_ms + med(work_sum),
        "residual_ms": wall_ms - coordinator_ms - robots_ms,
        "state_latency_us_median": percentile(latency_us, 50) if latency_us else None,
        "state_latency_us_p99": percentile(latency_us, 99) if latency_us else None,
        "state_bytes_mean": float(np.mean(state_bytes)) if state_bytes else None,
        "targets_bytes_mean": float(np.mean(targets_bytes)) if targets_bytes else None,
        "replay_verified": verified,
        "optimizer_replayed_steps": replayed,
        "expected_states": len(steps) * len(ids),
        "missing_states": len(missing),
        "missing_examples": [f"{rid} at step {k}" for k, rid in missing[:5]],
        "missing_steps": gaps[:5],
        "cores": cores,
    }
