"""Memory and CPU of a swarm's processes, read from /proc while it runs (VmHWM, PSS, utime/stime)."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any

from bench.pingpong import percentile

__all__ = ["ProcWatch", "read_proc", "machine_busy_s"]

_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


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
