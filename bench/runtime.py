"""Runtime cost: ``swarm run`` against ``swarm sim``, where a step's time goes, and scaling.

What is measured, and how (nothing in swarm/, coordinator/, robot_agent/,
transport/ or logs/ is changed to measure it):

* per-step time of ``swarm run`` and ``swarm sim`` on the same scenario and
  seed: the loop's wall time divided by the steps (start-up excluded), and the
  median step: for the run, of the periods between consecutive targets in the
  recording (their ``t_ns`` is the coordinator's clock when it starts
  deciding a step); for the sim, of its per-step progress ticks (the sim runs
  before and after the swarm; the less disturbed of the two is kept);
* the breakdown of a step: the recorded run is replayed in this process and
  each piece timed on the recorded inputs: the coordinator's decoding of the
  states, J (the union), the feasibility oracle, the optimizer's observe +
  propose (rebuilt from the scenario and seed as ``swarm replay --check``
  does, and checked to propose the recorded targets bit for bit) and the
  encoding of the targets; each robot's sensing (``visibility_polygon`` at its
  recorded pose) and its own codec. What is left of the wall time once the
  compute on the critical path is taken away (the coordinator's pieces plus
  the robots' work, which runs in parallel on at most ``os.cpu_count()``
  cores) is the bus round trip plus the per-message work and scheduling of
  M + 2 processes; it is compared with a plain Zenoh ping-pong
  (bench/pingpong.py), and the CPU all processes used per step with the
  compute done serially;
* start-up: launch to the coordinator's ready, with a timeline from the
  recording (tokens and ready events);
* memory and CPU per process: VmHWM, PSS and utime/stime of every child, read
  from /proc by a polling thread while the run goes on, and the whole
  machine's CPU (/proc/stat) to show other users' load;
* a failed run is described, not hidden: who died and how, and what the
  recorder saw (tokens that never came or came and went, robots never ready);
  a run whose child was killed from outside the launcher is tried once more;
* the pieces alone as the map and the team grow (bench/pieces.py).

Every figure comes from one run on this machine; compare ratios within a run,
not absolute times from different runs.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from bench import pieces, pingpong
from bench.pingpong import percentile
from bench.scenarios import scattered
from swarm.domain.errors import SwarmError
from swarm.app.launcher import Launcher
from swarm.domain.scenario import Scenario, load_scenario
from swarm.app.sim import simulate

__all__ = ["run", "markdown", "breakdown", "timeline", "diagnose", "ProcWatch", "read_proc", "machine_busy_s", "RUN_VS_SIM"]

RUN_VS_SIM = ("convex", "obstacles5")
_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _machine() -> dict[str, Any]:
    return {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.machine(),
        "mem_gib": round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1) if hasattr(os, "sysconf") else None,
    }


# --- /proc ------------------------------------------------------------------------------


def read_proc(pid: int, root: Path = Path("/proc"), *, rollup: bool = False) -> dict[str, float] | None:
    """Peak and current RSS (KiB) and CPU seconds (user, sys) of ``pid``; None once it is gone.

    rollup: also the proportional set size (``Pss``, ``Pss_Shmem``, KiB) from smaps_rollup.
    RSS counts every shared page in full in every process that maps it (Zenoh's
    shared-memory segments, mapped by each receiver, are such pages); PSS divides
    them among the processes, so PSS adds up to the real footprint.
    """
    try:
        status = (root / str(pid) / "status").read_text()
        stat = (root / str(pid) / "stat").read_text()
        smaps = (root / str(pid) / "smaps_rollup").read_text() if rollup else ""
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    out: dict[str, float] = {}
    for line in status.splitlines() + smaps.splitlines():
        key, _, value = line.partition(":")
        if key in ("VmHWM", "VmRSS", "Threads", "Pss", "Pss_Shmem"):
            out[key] = float(value.split()[0])  # kB (Threads: a count)
    fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) ": field 3 onwards
    out["utime_s"] = int(fields[11]) / _TICK
    out["stime_s"] = int(fields[12]) / _TICK
    return out if "VmHWM" in out else None


def machine_busy_s(root: Path = Path("/proc")) -> float | None:
    """CPU seconds all processes of the machine have used since boot (not idle, not waiting for I/O)."""
    try:
        fields = (root / "stat").read_text().splitlines()[0].split()[1:]
    except (OSError, IndexError):
        return None
    ticks = [int(v) for v in fields[:8]]  # user nice system idle iowait irq softirq steal
    return (sum(ticks) - ticks[3] - ticks[4]) / _TICK


class ProcWatch:
    """Polls /proc for every child of a launcher while it runs; keeps the last reading of each.

    VmHWM and the CPU times only grow, so the last reading before a process
    exits is its peak (to within one polling period of CPU time).
    """

    def __init__(self, launcher: Any, *, period: float = 0.25, rollup_every: int = 4) -> None:
        self.launcher = launcher  # anything with ``children``: [Child(role, id, proc)]
        self.period = period
        self.rollup_every = rollup_every  # smaps_rollup walks the mappings: read it less often
        self.last: dict[int, dict[str, Any]] = {}
        self.marks: dict[str, dict[str, float]] = {}
        self.pss_peak_kib = 0.0  # the largest sum of PSS over the children seen in one poll
        self.pss_shmem_at_peak_kib = 0.0
        self._polls = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, name="proc-watch", daemon=True)

    def __enter__(self) -> ProcWatch:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def poll(self, *, rollup: bool | None = None) -> None:
        self._polls += 1
        rollup = self._polls % self.rollup_every == 1 if rollup is None else rollup
        pss = shm = 0.0
        for c in list(self.launcher.children):
            if c.proc is None:
                continue
            reading = read_proc(c.proc.pid, rollup=rollup)
            if reading is None:
                continue
            with self._lock:
                prev = self.last.get(c.proc.pid, {})
                row = {"role": c.role, "id": c.id, **reading}
                for key in ("Pss", "Pss_Shmem"):
                    row[f"{key}_max"] = max(reading.get(key, 0.0), prev.get(f"{key}_max", 0.0))
                self.last[c.proc.pid] = row
            pss += reading.get("Pss", 0.0)
            shm += reading.get("Pss_Shmem", 0.0)
        if rollup and pss > self.pss_peak_kib:
            self.pss_peak_kib, self.pss_shmem_at_peak_kib = pss, shm

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            self.poll()

    def mark(self, name: str, *, rollup: bool = True) -> None:
        """Record the children's total CPU seconds now (all, and per role), under ``name``.

        ``launcher_s`` is this process: the launcher's hub session, which decodes every
        state too, plus this watcher's own polling. rollup: read PSS too (slower).
        """
        self.poll(rollup=rollup)
        with self._lock:
            rows = list(self.last.values())
        mark = {"t": time.perf_counter(), "user_s": sum(r["utime_s"] for r in rows), "sys_s": sum(r["stime_s"] for r in rows)}
        for role in ("robot", "coordinator", "recorder"):
            mark[f"{role}_s"] = sum(r["utime_s"] + r["stime_s"] for r in rows if r["role"] == role)
        me = os.times()
        mark["launcher_s"] = me.user + me.system
        mark["machine_s"] = machine_busy_s() or 0.0  # everyone's, also other users' work
        self.marks[name] = mark

    def memory(self) -> dict[str, Any]:
        """Peak RSS (VmHWM) and peak PSS per role, MiB; the swarm's peak summed PSS, GiB."""
        rows = list(self.last.values())
        robots = [r["VmHWM"] / 1024 for r in rows if r["role"] == "robot"]
        robots_pss = [r["Pss_max"] / 1024 for r in rows if r["role"] == "robot"]
        hwm = {r["role"]: r["VmHWM"] / 1024 for r in rows if r["role"] != "robot"}
        pss = {r["role"]: r["Pss_max"] / 1024 for r in rows if r["role"] != "robot"}
        return {
            "robot_hwm_mib_median": percentile(robots, 50) if robots else None,
            "robot_hwm_mib_max": max(robots) if robots else None,
            "robot_pss_mib_median": percentile(robots_pss, 50) if robots_pss else None,
            "coordinator_hwm_mib": hwm.get("coordinator"),
            "coordinator_pss_mib": pss.get("coordinator"),
            "recorder_hwm_mib": hwm.get("recorder"),
            "recorder_pss_mib": pss.get("recorder"),
            "sum_hwm_gib": sum(r["VmHWM"] for r in rows) / 2**20,
            "pss_peak_gib": self.pss_peak_kib / 2**20,
            "pss_shmem_at_peak_gib": self.pss_shmem_at_peak_kib / 2**20,
            "threads_max": max((r.get("Threads", 0) for r in rows), default=0),
            "processes_seen": len(rows),
        }

    def cpu(self, start: str, end: str) -> dict[str, float] | None:
        """Cores kept busy by the children between two marks, and the kernel's share of it."""
        a, b = self.marks.get(start), self.marks.get(end)
        if not a or not b or b["t"] <= a["t"]:
            return None
        user, sys_ = b["user_s"] - a["user_s"], b["sys_s"] - a["sys_s"]
        wall = b["t"] - a["t"]
        out = {"cores_busy": (user + sys_) / wall, "sys_share": sys_ / (user + sys_) if user + sys_ > 0 else 0.0, "wall_s": wall}
        for role in ("robot", "coordinator", "recorder", "launcher", "machine"):
            out[f"{role}_cores"] = (b[f"{role}_s"] - a[f"{role}_s"]) / wall
        return out


# --- one multi-process run ----------------------------------------------------------------


def _signal_name(status: int | None) -> str:
    if status is None:
        return "still running"
    if status < 0:
        try:
            return f"killed by {signal.Signals(-status).name}"
        except ValueError:
            return f"killed by signal {-status}"
    return f"exit status {status}"


def _run_swarm(ref: str, sc: Scenario, out: Path, *, step_timeout: float, startup_timeout: float) -> dict[str, Any]:
    """One ``swarm run`` with /proc polling; never raises for a failed run, describes it instead."""
    iterations = sc.optimizer.iterations
    res: dict[str, Any] = {"ok": False, "out": str(out)}
    watch: ProcWatch | None = None

    def progress(step: int, total: int, J: float, text: str) -> None:
        if watch is None:
            return
        # The final targets and the coordinator's "done" travel on different keys and may
        # be handled in either order: the last two steps both mark the end of the loop.
        if step == 0:
            watch.mark("first", rollup=False)
        elif step >= total - 2:
            watch.mark("last", rollup=False)

    def warn(msg: str) -> None:
        res.setdefault("warnings", []).append(msg)
        print(f"  {sc.name}: launcher warning: {msg}", file=sys.stderr)

    launcher = Launcher(ref, sc, out, step_timeout=step_timeout, startup_timeout=startup_timeout, progress=progress, warn=warn)
    t_launch_ns = time.time_ns()
    t0 = time.perf_counter()
    watch = ProcWatch(launcher)
    watch.mark("launch")
    with watch:
        try:
            launcher.start()
            res["startup_s"] = time.perf_counter() - t0
            watch.mark("ready")
            summary = launcher.wait()
            res.update(ok=True, loop_s=summary["loop_s"], per_step_ms=1e3 * summary["loop_s"] / iterations, J=summary["J"])
        except (SwarmError, OSError) as exc:
            res["error"] = f"{type(exc).__name__}: {exc}"
            res["failed_after_s"] = time.perf_counter() - t0
            # Who had already died, and how, before the launcher reaps the rest.
            res["exited_early"] = [
                {"role": c.role, "id": c.id, "pid": c.pid, "status": c.proc.returncode, "how": _signal_name(c.proc.returncode)}
                for c in launcher.children
                if c.proc is not None and c.proc.poll() is not None
            ]
            res["t_stop_ns"] = time.time_ns()
            watch.mark("failed")
            res["cpu_until_failure"] = watch.cpu("launch", "failed")
        finally:
            launcher.stop()
            watch.poll()
    res["memory"] = watch.memory()
    res["cpu_startup"] = watch.cpu("launch", "ready")
    res["cpu_loop"] = watch.cpu("first", "last")
    res["t_launch_ns"] = t_launch_ns
    if launcher.mcap_path.exists():
        try:
            res["timeline"] = timeline(launcher.mcap_path, t_launch_ns)
            if not res["ok"]:
                res["diagnosis"] = diagnose(launcher.mcap_path, sc, t_stop_ns=res.get("t_stop_ns"))
        except SwarmError as exc:
            res["timeline_error"] = str(exc)
    return res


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
    from swarm.domain.feasibility import Feasibility
    from logs.reader import read_recording
    from logs.replay import parse_run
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
        J = coverage(polygons, mission.free_area)
        t2 = clock()
        feas = Feasibility.for_mission(polygons, mission)
        t3 = clock()
        x_next = recorded.targets
        if stop_at is None or k < stop_at:
            x = np.array([s.pose for s in states], dtype=float)
            opt.observe(k, x, J)
            x_next = opt.propose(k, x, feas)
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


# --- the benchmark --------------------------------------------------------------------------


def _sim(sc: Scenario) -> tuple[Any, float, float]:
    """``swarm sim`` of ``sc``: the result, mean and median ms per step (from the per-step progress ticks)."""
    ticks: list[int] = []
    t1 = time.perf_counter_ns()
    sim = simulate(sc, progress=lambda k, K, J: ticks.append(time.perf_counter_ns()))
    steps_ms = np.diff([t1, *ticks]) / 1e6
    return sim, 1e3 * sim.loop_s / sc.optimizer.iterations, percentile(steps_ms, 50)


def _measure(ref: str, sc: Scenario, out: Path, *, step_timeout: float, startup_timeout: float, retries: int = 1) -> dict[str, Any]:
    """sim then run on the same scenario and seed, plus the breakdown; one retry if a child was killed from outside."""
    t0 = time.perf_counter()
    sim, sim_ms, sim_median = _sim(sc)
    attempts = []
    for attempt in range(retries + 1):
        dist = _run_swarm(ref, sc, out / f"attempt{attempt}", step_timeout=step_timeout, startup_timeout=startup_timeout)
        attempts.append(dist)
        killed = [e for e in dist.get("exited_early", []) if e["status"] is not None and e["status"] < 0]
        if dist["ok"] or not killed:
            break
        print(f"  {sc.name}: {killed[0]['role']} {killed[0]['id']} was {killed[0]['how']} from outside the launcher; retrying once", file=sys.stderr)
    dist = attempts[-1]
    # The sim once more after the run: of the two, keep the one less disturbed by other work.
    sim2, sim2_ms, sim2_median = _sim(sc)
    if sim2.J != sim.J:
        raise RuntimeError(f"{sc.name}: swarm sim gave two different J sequences for one scenario and seed")
    sim_ms, sim_median = (sim_ms, sim_median) if sim_median <= sim2_median else (sim2_ms, sim2_median)
    row: dict[str, Any] = {
        "scenario": sc.name,
        "robots": len(sc.robots),
        "processes": len(sc.robots) + 2,
        "iterations": sc.optimizer.iterations,
        "ok": dist["ok"],
        "sim_per_step_ms": sim_ms,
        "sim_per_step_ms_median": sim_median,
        "run_startup_s": dist.get("startup_s"),
        "memory": dist["memory"],
        "cpu_startup": dist["cpu_startup"],
        "cpu_loop": dist["cpu_loop"],
        "cpu_until_failure": dist.get("cpu_until_failure"),
        "timeline": dist.get("timeline"),
    }
    if len(attempts) > 1:
        row["earlier_attempts"] = [{k: a.get(k) for k in ("error", "exited_early", "diagnosis", "cpu_until_failure", "out")} for a in attempts[:-1]]
    if dist["ok"]:
        row.update(run_per_step_ms=dist["per_step_ms"], ratio=dist["per_step_ms"] / sim_ms, identical_J=dist["J"] == sim.J)
        row["breakdown"] = b = breakdown(out / f"attempt{len(attempts) - 1}" / "run.mcap", sc)
        row["run_per_step_ms_median"] = b["wall_ms_median"]
        row["ratio_median"] = b["wall_ms_median"] / sim_median
    else:
        row.update({k: dist.get(k) for k in ("error", "failed_after_s", "exited_early", "diagnosis", "warnings", "out")})
    row["wall_s"] = time.perf_counter() - t0
    return row


def run(
    *,
    robots: Sequence[int] = (4, 8, 16, 32, 64),
    iterations: int = 100,
    scale_iterations: int = 50,
    out: str = "bench/results",
    startup_timeout: float = 90.0,
    step_timeout: float = 60.0,
    keep: str | None = None,
    command: str | None = None,
) -> dict[str, Any]:
    """Measure everything and write ``out/runtime.json`` and ``out/runtime.md``."""
    t_start = time.perf_counter()
    results: dict[str, Any] = {
        "machine": _machine(),
        "command": command or " ".join(["python -m bench", *sys.argv[1:]]),
        "iterations": iterations,
        "scale_iterations": scale_iterations,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    work = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="bench-runtime-"))
    work.mkdir(parents=True, exist_ok=True)
    failed = False  # or anything odd: then the runs' recordings and logs are kept
    try:
        # 1. The floor: plain Zenoh between two processes, on idle cores and with one core kept
        # busy; measured again at the end, and the better of the two kept for each.
        floors = [_pingpong(spin=False), _pingpong(spin=True)]
        print(f"ping-pong: {_floor_us(floors[0]):.0f} us median round trip (200 B), {_floor_us(floors[1]):.0f} us with a core kept busy", file=sys.stderr)
        # 2. The pieces alone, while nothing of ours runs beside them.
        results["pieces"] = pieces.run()
        # 3. run vs sim, same scenario and seed, with the breakdown of a step.
        rows = []
        for ref in RUN_VS_SIM:
            sc = load_scenario(ref).replace(iterations=iterations)
            row = _measure(ref, sc, work / ref, step_timeout=step_timeout, startup_timeout=startup_timeout)
            failed |= not row["ok"]
            rows.append(row)
            print(_line(row), file=sys.stderr)
        results["run_vs_sim"] = rows
        # 4. Scaling with robot processes on the generated 60 m x 60 m scenario.
        scale = []
        for m in robots:
            path = work / f"scattered{m}.toml"
            path.write_text(scattered(m))
            sc = load_scenario(str(path)).replace(iterations=scale_iterations)
            row = _measure(str(path), sc, work / f"scale{m}", step_timeout=step_timeout, startup_timeout=startup_timeout)
            failed |= not row["ok"]
            scale.append(row)
            print(_line(row), file=sys.stderr)
        results["scaling"] = scale
        floors += [_pingpong(spin=False), _pingpong(spin=True)]
        print(f"ping-pong again: {_floor_us(floors[2]):.0f} us, {_floor_us(floors[3]):.0f} us with a core kept busy", file=sys.stderr)
        results["pingpong"] = {
            "round_trips": floors[0]["round_trips"],
            "runs": [{"spin": f["spin"], "median_us": _floor_us(f), "machine_cores": f.get("machine_cores")} for f in floors],
            "results": [
                {**r, "spin": spin}
                for spin in (False, True)
                for r in min((f for f in floors if f["spin"] == spin), key=_floor_us)["results"]
            ],
        }
    except BaseException:
        failed = True
        print(f"the benchmark stopped; its runs so far are kept in {work}", file=sys.stderr)
        raise
    finally:
        failed |= any(r.get("breakdown", {}).get("missing_states") for r in results.get("run_vs_sim", []) + results.get("scaling", []))
        if not keep and not failed:
            shutil.rmtree(work, ignore_errors=True)
        else:
            results["kept_runs"] = str(work)
    results["wall_s"] = time.perf_counter() - t_start
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "runtime.json").write_text(json.dumps(results, indent=1))
    (out_dir / "runtime.md").write_text(markdown(results))
    print(f"wrote {out_dir / 'runtime.json'} and {out_dir / 'runtime.md'} in {results['wall_s']:.0f} s", file=sys.stderr)
    if failed:
        print(f"some runs failed or their recordings lack messages; recordings and logs are kept in {work}", file=sys.stderr)
    return results


def _pingpong(*, spin: bool) -> dict[str, Any]:
    """bench/pingpong.py, plus how busy the whole machine was meanwhile (the ping-pong alone keeps about one core busy)."""
    m0, t0 = machine_busy_s(), time.perf_counter()
    pp = pingpong.measure(spin=spin)
    m1, t1 = machine_busy_s(), time.perf_counter()
    pp["machine_cores"] = (m1 - m0) / (t1 - t0) if m0 is not None and m1 is not None else None
    return pp


def _floor_us(pp: dict[str, Any]) -> float:
    """The 200 B 'channel' median of one ping-pong measurement."""
    return float(next(r["median_us"] for r in pp["results"] if r["mode"] == "channel" and r["bytes"] == 200))


def _line(row: dict[str, Any]) -> str:
    if not row["ok"]:
        return f"{row['scenario']} ({row['robots']} robots): FAILED: {row['error']}"
    return (
        f"{row['scenario']} ({row['robots']} robots): sim {row['sim_per_step_ms']:.1f} ms/step, run {row['run_per_step_ms']:.1f} ms/step "
        f"(x{row['ratio']:.2f}), start-up {row['run_startup_s']:.1f} s, identical J: {row['identical_J']}"
    )


# --- the report -------------------------------------------------------------------------------


def _f(v: Any, fmt: str = ".1f", none: str = "–") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return none
    return format(v, fmt)


def markdown(results: dict[str, Any]) -> str:
    """The report, generated from the JSON dict that ``run`` writes (never edited by hand)."""
    m = results["machine"]
    pp_rows = results.get("pingpong", {}).get("results", [])
    # The floor for a running swarm (which keeps the cores busy): the busy-core ping-pong if measured.
    busy = [r for r in pp_rows if r.get("spin")] or pp_rows
    floor = next((r["median_us"] for r in busy if r["mode"] == "channel" and r["bytes"] == 200), None)
    lines = [
        f"Generated by `{results['command']}` on {m['platform']} ({m['processor']}), os.cpu_count() = {m['cpus']}, "
        f"{_f(m.get('mem_gib'), 'g')} GiB, Python {m['python']}; whole benchmark {_f(results.get('wall_s'), '.0f')} s "
        f"(started {results.get('started', '?')}).",
        "",
        f"One run per row on a shared machine: compare ratios within a table. {results['iterations']} steps per run vs sim run, "
        f"{results['scale_iterations']} per scaling run.",
        "",
        "## swarm run vs swarm sim (same scenario and seed)",
        "",
        "ms per step: mean = loop time / steps; median over steps (robust to bursts of other work on a shared machine). "
        "Σ pieces: the replayed compute of one step done serially (see below), which should be close to sim's median.",
        "",
        "| scenario | robots | sim mean | sim median | Σ pieces | run mean | run median | run / sim (medians) | run start-up s | same J |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in results.get("run_vs_sim", []):
        if r["ok"]:
            lines.append(
                f"| {r['scenario']} | {r['robots']} | {r['sim_per_step_ms']:.2f} | {r['sim_per_step_ms_median']:.2f} | "
                f"{r['breakdown']['compute_serial_ms']:.2f} | {r['run_per_step_ms']:.2f} | {r['run_per_step_ms_median']:.2f} | "
                f"{r['ratio_median']:.2f} | {_f(r['run_startup_s'])} | {'yes' if r['identical_J'] else 'NO'} |"
            )
        else:
            lines.append(f"| {r['scenario']} | {r['robots']} | {r['sim_per_step_ms']:.2f} | {r['sim_per_step_ms_median']:.2f} | – | FAILED | | | | |")
    rows = [r for r in results.get("run_vs_sim", []) + results.get("scaling", []) if r["ok"]]
    lines += [
        "",
        "## Where a step's time goes (`swarm run`, ms per step, medians over steps)",
        "",
        "Each piece is replayed in one process on the recorded inputs: the coordinator's decoding of the M states, J (the union), "
        "the feasibility oracle, the optimizer's observe + propose (rebuilt from the scenario and seed; 'replay ok': it "
        "proposes the recorded targets bit for bit) and the encoding of the targets; each robot's sensing (visibility polygon "
        "at its recorded pose) and its own codec (encode its state, decode the targets). Σ: summed over the robots.",
        "",
        "| scenario | robots | decode | J union | feasibility | optimizer | encode | coordinator | sensing Σ (slowest) | robot codec Σ | replay ok |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        b = r["breakdown"]
        c = b["coordinator_ms"]
        lines.append(
            f"| {r['scenario']} | {r['robots']} | {c['decode']:.2f} | {c['union']:.2f} | {c['feasibility']:.2f} | {c['optimizer']:.2f} | "
            f"{c['encode']:.2f} | {b['coordinator_total_ms']:.2f} | {b['sensing_sum_ms']:.2f} ({b['sensing_max_ms']:.2f}) | "
            f"{b['robot_codec_sum_ms']:.2f} | {_replay_cell(b)} |"
        )
    for r in rows:
        b = r["breakdown"]
        if b.get("missing_states") or b.get("missing_steps"):
            lines.append(
                f"- {r['scenario']}: the recording lacks {b['missing_states']} of {b['expected_states']} robot states "
                f"({', '.join(b['missing_examples'])}) and targets of steps {b['missing_steps'] or 'none'}, although the run "
                "completed (the coordinator had them all): the recorder missed them."
            )
    lines += [
        "",
        "Wall: the median period between consecutive targets in the recording (mean, p99). Critical path: the coordinator's pieces "
        f"+ the robots' work in parallel (max of the slowest robot and all robots' work / {m['cpus']} cores). Rest = wall − critical "
        "path: the bus round trip, the Python between socket and loop in every process, the recorder, and scheduling M + 2 "
        "processes on the cores"
        + (f"; rest / floor: in units of the plain Zenoh round trip ({floor:.0f} µs, 200 B, a core kept busy, below)" if floor else "")
        + ". State hop: robot's sensing time stamp → recorder's receive time. CPU: what all the swarm's processes used per "
        "step during the loop (from /proc), against the same work done serially in one process (Σ compute).",
        "",
        "| scenario | robots | wall (mean, p99) | critical path | rest | rest / floor | state hop µs (p99) | CPU ms/step: children (robots, coordinator, recorder) + launcher | Σ compute | CPU / Σ compute |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        b = r["breakdown"]
        cl = r.get("cpu_loop") or {}
        w = b["wall_ms_median"]
        cpu = (lambda key: cl[key] * w if key in cl else None)  # noqa: E731
        lines.append(
            f"| {r['scenario']} | {r['robots']} | {w:.2f} ({_f(b['wall_ms_mean'], '.2f')}, {_f(b['wall_ms_p99'], '.1f')}) | "
            f"{b['compute_critical_ms']:.2f} | {b['residual_ms']:.2f} | {_f(1e3 * b['residual_ms'] / floor if floor else None, '.0f')} | "
            f"{_f(b['state_latency_us_median'], '.0f')} ({_f(b['state_latency_us_p99'], '.0f')}) | "
            f"{_f(cpu('cores_busy'))} ({_f(cpu('robot_cores'))}, {_f(cpu('coordinator_cores'))}, {_f(cpu('recorder_cores'))}) + {_f(cpu('launcher_cores'))} | "
            f"{b['compute_serial_ms']:.2f} | {_f(cpu('cores_busy') / b['compute_serial_ms'] if cl else None, '.1f')} |"
        )
    lines += _breakdown_notes(rows, floor)
    if pp_rows:
        runs = results["pingpong"].get("runs", [])
        lines += [
            "",
            f"## Plain Zenoh ping-pong between two processes (the floor), {results['pingpong']['round_trips']} round trips",
            "",
            "Peer mode, multicast scouting off, 127.0.0.1, CongestionControl.BLOCK, msgpack payloads. 'channel': FIFO `recv()` in "
            "the main thread; 'queue': callback → `queue.Queue` → main thread, as the agents receive. 'cores': idle, or one kept "
            "busy by a third process (on a virtual machine, waking a halted vCPU for every message can triple a round trip; a "
            "running swarm keeps the cores busy, so the busy-core figure is the floor used above)."
            + (
                " Each measured before and after the swarms (200 B channel medians "
                + ", ".join(f"{'busy' if r['spin'] else 'idle'} {r['median_us']:.0f} µs (machine {_f(r['machine_cores'], '.2f')} cores)" for r in runs)
                + "); the lower of each pair is shown."
                if runs
                else ""
            ),
            "",
            "| cores | receive | payload B | median µs | p99 µs | min µs |",
            "|---|---|---:|---:|---:|---:|",
        ]
        for r in pp_rows:
            lines.append(
                f"| {'one busy' if r.get('spin') else 'idle'} | {r['mode']} | {r['bytes']} | {r['median_us']:.0f} | {r['p99_us']:.0f} | {r['min_us']:.0f} |"
            )
    scale = results.get("scaling", [])
    if scale:
        lines += [
            "",
            "## Scaling: robot processes on the generated 60 m × 60 m scenario (`bench/scenarios.py` `scattered`, 24 boxes)",
            "",
            "Start-up: launch → coordinator ready. CPU: cores kept busy by all children during start-up (until the failure for a "
            "failed run) and during the step loop (utime + stime from /proc), the kernel's share of it, and what the whole machine "
            "used meanwhile (/proc/stat: ours, the launcher and other users' work). Memory per process: peak RSS "
            "(VmHWM) and peak PSS (from smaps_rollup, about once a second). RSS counts a shared page in full in every process that "
            "maps it: Zenoh gives each publishing process a shared-memory segment (`transport/shared_memory`, 16 MiB pool, used "
            "for messages of 3 KiB or more, such as robot states) and every receiver maps the segments of its senders. PSS shares "
            "such pages out, so Σ PSS is the swarm's real footprint (children only; the shared-memory part in brackets).",
            "",
            "| robots | processes | status | start-up s | sim ms/step median (mean) | run ms/step median (mean) | run / sim (medians) | CPU start-up (sys) | CPU loop (sys) | machine CPU start-up, loop | robot RSS MiB median (max) | robot PSS MiB | coordinator RSS / PSS MiB | recorder RSS / PSS MiB | Σ RSS GiB | Σ PSS GiB (shm) | threads / process |",
            "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in scale:
            mem, cl = r["memory"], r.get("cpu_loop") or {}
            cs = r.get("cpu_startup") or r.get("cpu_until_failure") or {}
            status = "ok" if r["ok"] else "FAILED"
            if r.get("earlier_attempts"):
                status += f" (after {len(r['earlier_attempts'])} failed attempt)"
            lines.append(
                f"| {r['robots']} | {r['processes']} | {status} | {_f(r.get('run_startup_s'))} | "
                f"{r['sim_per_step_ms_median']:.1f} ({r['sim_per_step_ms']:.1f}) | "
                f"{_f(r.get('run_per_step_ms_median'))} ({_f(r.get('run_per_step_ms'))}) | {_f(r.get('ratio_median'), '.2f')} | "
                f"{_f(cs.get('cores_busy'), '.2f')} ({_f(100 * cs['sys_share'] if cs else None, '.0f')}%) | "
                f"{_f(cl.get('cores_busy'), '.2f')} ({_f(100 * cl['sys_share'] if cl else None, '.0f')}%) | "
                f"{_f(cs.get('machine_cores'), '.2f')}, {_f(cl.get('machine_cores'), '.2f')} | "
                f"{_f(mem.get('robot_hwm_mib_median'), '.0f')} ({_f(mem.get('robot_hwm_mib_max'), '.0f')}) | {_f(mem.get('robot_pss_mib_median'), '.0f')} | "
                f"{_f(mem.get('coordinator_hwm_mib'), '.0f')} / {_f(mem.get('coordinator_pss_mib'), '.0f')} | "
                f"{_f(mem.get('recorder_hwm_mib'), '.0f')} / {_f(mem.get('recorder_pss_mib'), '.0f')} | {_f(mem.get('sum_hwm_gib'), '.2f')} | "
                f"{_f(mem.get('pss_peak_gib'), '.2f')} ({_f(mem.get('pss_shmem_at_peak_gib'), '.2f')}) | {_f(mem.get('threads_max'), '.0f')} |"
            )
        lines += ["", *_scaling_notes(results)]
        tl = [r for r in scale if r.get("timeline")]
        if tl:
            lines += [
                "",
                "Start-up timeline, seconds after launch (recorder receive times):",
                "",
                "| robots | recorder ready | coordinator token | first robot token | last robot token | last robot ready | first targets |",
                "|---:|---:|---:|---:|---:|---:|---:|",
            ]
            for r in tl:
                t = r["timeline"]
                lines.append(
                    f"| {r['robots']} | {_f(t['recorder_ready_s'])} | {_f(t['coordinator_token_s'])} | {_f(t['first_robot_token_s'])} | "
                    f"{_f(t['last_robot_token_s'])} | {_f(t['last_robot_ready_s'])} | {_f(t['first_targets_s'])} |"
                )
    failures = [r for r in results.get("run_vs_sim", []) + scale if not r["ok"] or r.get("earlier_attempts")]
    if failures:
        lines += ["", "## Failures", ""]
        for r in failures:
            for a in r.get("earlier_attempts", []) + ([r] if not r["ok"] else []):
                lines.append(f"- **{r['scenario']}, {r['robots']} robots**: {a.get('error')}")
                for e in a.get("exited_early") or []:
                    lines.append(f"  - {e['role']} {e['id']} (pid {e['pid']}) {e['how']} before the launcher stopped it")
                cf = a.get("cpu_until_failure")
                if cf:
                    lines.append(
                        f"  - from launch to the failure the children kept {cf['cores_busy']:.2f} of {m['cpus']} cores busy "
                        f"({100 * cf['sys_share']:.0f}% in the kernel)"
                    )
                d = a.get("diagnosis")
                if d:
                    lines.append(
                        f"  - recorder saw: coordinator token {'yes' if d['coordinator_token_seen'] else 'no'}, coordinator ready "
                        f"{'yes' if d['coordinator_ready'] else 'no'}, {d['steps_decided']} steps decided, "
                        f"{d['token_losses_before_stop']} liveliness losses before the stop ({', '.join(d['tokens_lost'][:8]) or 'none'})"
                    )
                    lines.append(
                        f"  - at the stop the recorder saw {d['robot_tokens_up_at_stop']} of {r['robots']} robot tokens up, the coordinator's "
                        f"{'up' if d['coordinator_token_up_at_stop'] else 'down'}; the coordinator starts only once every robot's token is up "
                        "and every robot has said ready"
                    )
                    lines.append(
                        f"  - robots never alive: {', '.join(d['robots_never_alive']) or 'none'}; never ready: "
                        f"{', '.join(d['robots_never_ready']) or 'none'}; no step-0 state: {', '.join(d['robots_without_step0_state']) or 'none'}"
                    )
    p = results.get("pieces")
    if p:
        lines += [
            "",
            "## The pieces alone (`bench/pieces.py`, best of a few calls, ms)",
            "",
            "Visibility polygon per robot vs obstacle edges (boxes in a 30 m square; random free positions):",
            "",
            "| edges | range m | edges in range (mean) | median over positions ms | p90 ms |",
            "|---:|---:|---:|---:|---:|",
        ]
        for r in p["visibility"]:
            lines.append(f"| {r['edges']} | {r['range_m']:g} | {r['edges_in_range_mean']:.0f} | {r['median_ms']:.3f} | {r['p90_ms']:.3f} |")
        lines += [
            "",
            "Coordinator pieces vs team size M (scattered scenario, robots spread at random, L = 21, N = 30):",
            "",
            "| M | J union | feasibility | CAO observe + propose | vertices per polygon |",
            "|---:|---:|---:|---:|---:|",
        ]
        for r in p["coordinator"]:
            lines.append(f"| {r['robots']} | {r['union_ms']:.2f} | {r['feasibility_ms']:.2f} | {r['cao_step_ms']:.2f} | {r['polygon_vertices_mean']:.0f} |")
        lines += ["", "CAO step vs regressor terms L (window L + T_h):", "", "| L | M | window | CAO step ms | least-squares fit ms |", "|---:|---:|---:|---:|---:|"]
        for r in p["cao_terms"]:
            lines.append(f"| {r['L']} | {r['robots']} | {r['window']} | {r['cao_step_ms']:.3f} | {r['fit_ms']:.3f} |")
    return "\n".join(lines) + "\n"


def _breakdown_notes(rows: list[dict[str, Any]], floor: float | None) -> list[str]:
    """Sentences computed from the breakdown rows: what is not compute, and what the processes cost."""
    rows = [r for r in rows if r.get("cpu_loop")]
    if not rows:
        return []
    rest = [(r["breakdown"]["residual_ms"], r) for r in rows]
    cpu = [(r["cpu_loop"]["cores_busy"] * r["breakdown"]["wall_ms_median"] / r["breakdown"]["compute_serial_ms"], r) for r in rows]
    lo, hi = min(rest, key=lambda t: t[0]), max(rest, key=lambda t: t[0])
    notes = [
        "",
        f"- Not compute: the rest is {lo[0]:.1f} ms ({lo[1]['scenario']}) to {hi[0]:.1f} ms ({hi[1]['scenario']}) per step"
        + (f", {1e3 * lo[0] / floor:.0f}× to {1e3 * hi[0] / floor:.0f}× the plain Zenoh round trip." if floor else "."),
        f"- The swarm's processes use {min(c for c, _ in cpu):.1f}× to {max(c for c, _ in cpu):.1f}× the CPU that the same step's compute "
        "takes in one process (the launcher not counted).",
    ]
    return notes


def _replay_cell(b: dict[str, Any]) -> str:
    ok = "yes" if b["replay_verified"] else "NO"
    if b.get("optimizer_replayed_steps", b["steps"]) < b["steps"]:
        return f"{ok}, first {b['optimizer_replayed_steps']} of {b['steps']} steps"
    return ok


def _scaling_notes(results: dict[str, Any]) -> list[str]:
    """Sentences computed from the scaling rows: growth, CPU saturation, failures."""
    cpus = results["machine"]["cpus"] or 1
    ok = [r for r in results.get("scaling", []) if r["ok"]]
    notes = []
    if len(ok) >= 2:
        a, b = ok[0], ok[-1]
        notes.append(
            f"- From {a['robots']} to {b['robots']} robots (×{b['robots'] / a['robots']:g}): `swarm run` median step ×"
            f"{b['run_per_step_ms_median'] / a['run_per_step_ms_median']:.1f}, `swarm sim` ×"
            f"{b['sim_per_step_ms_median'] / a['sim_per_step_ms_median']:.1f}, "
            f"start-up ×{b['run_startup_s'] / a['run_startup_s']:.1f}, Σ PSS ×{b['memory']['pss_peak_gib'] / a['memory']['pss_peak_gib']:.1f} "
            f"({a['memory']['pss_peak_gib']:.2f} → {b['memory']['pss_peak_gib']:.2f} GiB)."
        )
    swarm_cores = lambda r: r["cpu_loop"]["cores_busy"] + r["cpu_loop"].get("launcher_cores", 0.0)  # noqa: E731
    busy = [r for r in ok if r.get("cpu_loop") and swarm_cores(r) >= 0.85 * cpus]
    if busy:
        r = busy[0]
        notes.append(
            f"- From {r['robots']} robots on, the swarm (its processes and the launcher) keeps {swarm_cores(r):.2f} of the {cpus} cores "
            f"busy during the loop (the whole machine {_f(r['cpu_loop'].get('machine_cores'), '.2f')}): the step is CPU-bound, and more "
            "robot processes only queue for the same cores."
        )
    for r in results.get("scaling", []):
        if not r["ok"]:
            notes.append(f"- {r['robots']} robots ({r['processes']} processes): FAILED after {_f(r.get('failed_after_s'), '.0f')} s, see Failures.")
    return notes
