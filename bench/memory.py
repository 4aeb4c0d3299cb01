"""Bounded memory: peak RSS of the coordinator under a far-future state flood and over a long run.

``python -m bench memory`` (about 3-4 minutes on 2 cores) writes ``memory.json``
and ``memory.md``. Everything is a real multi-process ``swarm run`` (recorder,
coordinator, one process per robot, in the clear) of the ``convex`` scenario
with CAO, the optimizer that keeps a window of past measurements; peaks are
the kernel's ``VmHWM`` of each process, read from /proc while it runs.

* flood: two runs of the same scenario and seed, one undisturbed, one into
  which a plain Zenoh session publishes well-formed states at the vertex limit
  (about 360 KB each) on r1's key, for steps far beyond the run. The
  coordinator's peak with and without the flood; the flood must be dropped
  and counted (``too_far_ahead``) and J must equal ``swarm sim``'s.
* long: one run of 20,000 steps; the coordinator's peak after step 2,000 and
  at the end, as a ratio measured in one run (the robots' and the
  recorder's too).
* summary building of that run's recording, each in a fresh process: the
  streamed ``summary.json`` of the whole recording and of its first tenth (a
  copy cut short, read up to its last whole record), and, for comparison,
  reading the whole recording into memory as the summary used to.

Every figure comes from one run on this machine; compare ratios within a run.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.procwatch import read_proc
from swarm.app.launcher import Launcher
from swarm.app.sim import simulate
from swarm.domain.scenario import Scenario, load_scenario
from transport import keys
from transport.messages import MAX_POLYGON_VERTICES, RobotState
from transport.presence import wait_for_roles
from transport.zenoh_bus import ZenohBus, ZenohOptions

__all__ = ["run", "flood", "long_run", "summary_peaks", "write_report"]

SCENARIO = "convex"
ALGORITHM = "cao"
SEED = 1


def _scenario(iterations: int) -> Scenario:
    return load_scenario(SCENARIO).replace(iterations=iterations, algorithm=ALGORITHM, seed=SEED)


class _Peaks:
    """Polls VmHWM (peak RSS, KiB) of a launcher's children; keeps the last reading of each role and id."""

    def __init__(self, launcher: Launcher, period: float = 0.1) -> None:
        self.launcher = launcher
        self.period = period
        self.hwm: dict[tuple[str, str], float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="peaks", daemon=True)

    def __enter__(self) -> _Peaks:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def poll(self) -> None:
        for c in list(self.launcher.children):
            reading = read_proc(c.pid) if c.proc is not None else None
            if reading is not None:
                self.hwm[(c.role, c.id)] = max(self.hwm.get((c.role, c.id), 0.0), reading["VmHWM"])

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            self.poll()

    def mib(self, role: str) -> float:
        """The largest peak of any process of ``role``, MiB."""
        return round(max(v for (r, _), v in self.hwm.items() if r == role) / 1024, 1)


def _wait_step(launcher: Launcher, k: int, timeout: float = 600.0) -> None:
    """Until the run has decided step ``k``; RuntimeError if a child exits first or time runs out."""
    deadline = time.monotonic() + timeout
    while launcher.last_step < k:
        gone = [f"{c.role} {c.id}" for c in launcher.children if not c.alive()]
        if gone or time.monotonic() > deadline:
            raise RuntimeError(f"step {k} not reached ({', '.join(gone) or 'timeout'}, at step {launcher.last_step})")
        time.sleep(0.02)


def _far_future_state(step: int) -> bytes:
    """A well-formed state for r1 at the vertex limit (a ring of MAX_POLYGON_VERTICES points)."""
    ring = np.linspace(0.0, 2 * np.pi, MAX_POLYGON_VERTICES, endpoint=False)
    polygon = np.stack([5.0 + 4.0 * np.cos(ring), 5.0 + 4.0 * np.sin(ring)], axis=1)
    return RobotState("r1", step, (5.0, 5.0), polygon, 1).to_msgpack()


def flood(*, states: int, iterations: int, out: Path) -> dict[str, Any]:
    """Coordinator peak RSS of an undisturbed run and of one flooded with ``states`` far-future states."""
    sc = _scenario(iterations)
    sim_J = simulate(sc).J
    row: dict[str, Any] = {"scenario": SCENARIO, "algorithm": ALGORITHM, "iterations": iterations, "states": states}
    for case in ("undisturbed", "flooded"):
        launcher = Launcher(SCENARIO, sc, out / case)
        try:
            launcher.start()
            with _Peaks(launcher) as peaks:
                sent = 0
                if case == "flooded":
                    payload = _far_future_state(10**6)
                    row["state_bytes"] = len(payload)
                    _wait_step(launcher, 20)
                    t0 = time.perf_counter()
                    with ZenohBus(ZenohOptions(connect=[launcher.hub])) as bus:
                        wait_for_roles(bus, launcher.run_id, ["coordinator", "recorder"], 30.0, who="bench")
                        for i in range(states):
                            bus.publish(keys.robot_state(launcher.run_id, "r1"), _far_future_state(10**6 + i))
                            sent += len(payload)
                    row["flood_s"] = round(time.perf_counter() - t0, 2)
                    row["flood_mb"] = round(sent / 1e6, 1)
                summary = launcher.wait()
                peaks.poll()
        finally:
            launcher.stop()
        row[f"{case}_coordinator_peak_mib"] = peaks.mib("coordinator")
        row[f"{case}_identical_J"] = summary["J"] == sim_J
        row[f"{case}_dropped"] = summary["dropped"]
    row["ratio"] = round(row["flooded_coordinator_peak_mib"] / row["undisturbed_coordinator_peak_mib"], 3)
    row["flood_dropped_and_counted"] = row["flooded_dropped"].get("too_far_ahead") == states
    return row


def long_run(*, iterations: int, mark: int, out: Path) -> tuple[dict[str, Any], Path]:
    """Peaks of every role after step ``mark`` and at the end of one ``iterations``-step run."""
    sc = _scenario(iterations)
    launcher = Launcher(SCENARIO, sc, out / "long")
    at_mark: dict[str, float] = {}
    try:
        t0 = time.perf_counter()
        launcher.start()
        with _Peaks(launcher) as peaks:
            _wait_step(launcher, mark)
            peaks.poll()
            at_mark = {role: peaks.mib(role) for role in ("coordinator", "recorder", "robot")}
            t_mark = time.perf_counter() - t0
            summary = launcher.wait()
            peaks.poll()
        wall = time.perf_counter() - t0
    finally:
        launcher.stop()
    row: dict[str, Any] = {
        "scenario": SCENARIO,
        "algorithm": ALGORITHM,
        "robots": len(sc.robots),
        "iterations": iterations,
        "mark": mark,
        "steps_recorded": len(summary["J"]),
        "wall_s": round(wall, 1),
        "mark_s": round(t_mark, 1),
        "recording_mb": round(launcher.mcap_path.stat().st_size / 1e6, 1),
        "recording_complete": summary["recording_complete"],
    }
    for role in ("coordinator", "recorder", "robot"):
        row[f"{role}_peak_mib_at_mark"] = at_mark[role]
        row[f"{role}_peak_mib_at_end"] = peaks.mib(role)
        row[f"{role}_ratio"] = round(peaks.mib(role) / at_mark[role], 3)
    return row, launcher.mcap_path


_MEASURE = """
import json, resource, sys
from pathlib import Path
what, path, iterations = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
from logs.reader import read_recording
from swarm.app.launcher import summary_from_recording
from swarm.domain.scenario import load_scenario
sc = load_scenario({scenario!r}).replace(iterations=iterations, algorithm={algorithm!r}, seed={seed!r})
steps = messages = 0
if what == "streamed":
    s = summary_from_recording(path, sc)
    json.dumps(s)
    steps, messages = len(s["J"]), sum(s["messages"].values())
elif what == "held":
    rec = read_recording(path)
    messages = len(rec.messages)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({{"peak_mib": round(peak, 1), "steps": steps, "messages": messages}}))
"""


def _measure(what: str, path: Path, iterations: int) -> dict[str, Any]:
    code = _MEASURE.format(scenario=SCENARIO, algorithm=ALGORITHM, seed=SEED)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", code, what, str(path), str(iterations)], capture_output=True, text=True, timeout=600, check=True)
    return {**json.loads(res.stdout.strip().splitlines()[-1]), "wall_s": round(time.perf_counter() - t0, 1)}


def summary_peaks(path: Path, *, iterations: int, fraction: float = 0.1) -> dict[str, Any]:
    """Peak RSS of building summary.json from the whole recording and from its first ``fraction``."""
    part = path.with_name("part.mcap")
    with open(path, "rb") as f, open(part, "wb") as g:
        g.write(f.read(int(path.stat().st_size * fraction)))
    row: dict[str, Any] = {
        "imports_only": _measure("nothing", path, iterations),
        "streamed_part": _measure("streamed", part, iterations),
        "streamed_whole": _measure("streamed", path, iterations),
        "held_whole": _measure("held", path, iterations),  # every message in memory, as the summary used to read it
    }
    part.unlink()
    base = row["imports_only"]["peak_mib"]
    row["streamed_ratio"] = round(row["streamed_whole"]["peak_mib"] / row["streamed_part"]["peak_mib"], 3)
    row["streamed_growth_mib"] = round(row["streamed_whole"]["peak_mib"] - base, 1)
    row["held_growth_mib"] = round(row["held_whole"]["peak_mib"] - base, 1)
    return row


def _report(result: dict[str, Any]) -> str:
    f, lr, s = result["flood"], result["long"], result["summary"]
    lines = [
        "# Memory benchmark",
        "",
        f"`{result['command']}` on {result['machine']}, {result['date']} ({result['wall_s']:.0f} s).",
        f"Every run is a real multi-process `swarm run` ({SCENARIO}, {ALGORITHM}, seed {SEED}, in the clear); peaks are VmHWM from /proc.",
        "",
        "## Far-future state flood",
        "",
        f"{f['states']} well-formed states of {f['state_bytes'] / 1e3:.0f} KB ({f['flood_mb']} MB in {f['flood_s']} s) on r1's key, "
        f"for steps far beyond a {f['iterations']}-step run, published after step 20 from a plain Zenoh session.",
        "",
        "| run | coordinator peak RSS | J equals swarm sim's | dropped by the coordinator |",
        "|---|---|---|---|",
        f"| undisturbed | {f['undisturbed_coordinator_peak_mib']} MiB | {f['undisturbed_identical_J']} | {f['undisturbed_dropped'] or 'none'} |",
        f"| flooded | {f['flooded_coordinator_peak_mib']} MiB | {f['flooded_identical_J']} | {f['flooded_dropped']} |",
        "",
        f"Flooded / undisturbed peak: **{f['ratio']}** (before the window the coordinator kept every such state: 60 -> 450 MB for 215 MB). "
        "None is kept now; what remains of the peak is transient: payloads queued in the coordinator's inbox while it decodes "
        "them more slowly than they arrive (it varies with the machine's load from run to run).",
        "",
        f"## A {lr['iterations']:,}-step run",
        "",
        f"{lr['robots']} robots, {lr['steps_recorded']:,} steps in {lr['wall_s']} s, a {lr['recording_mb']} MB recording (complete: {lr['recording_complete']}).",
        "",
        f"| process | peak RSS after step {lr['mark']:,} | at the end (step {lr['iterations']:,}) | ratio |",
        "|---|---|---|---|",
    ]
    for role in ("coordinator", "recorder", "robot"):
        lines.append(f"| {role} | {lr[f'{role}_peak_mib_at_mark']} MiB | {lr[f'{role}_peak_mib_at_end']} MiB | **{lr[f'{role}_ratio']}** |")
    part, whole, held, base = s["streamed_part"], s["streamed_whole"], s["held_whole"], s["imports_only"]
    lines += [
        "",
        "## Building summary.json from that recording (each in a fresh process)",
        "",
        "| what | steps | messages | peak RSS | time |",
        "|---|---|---|---|---|",
        f"| imports only | | | {base['peak_mib']} MiB | {base['wall_s']} s |",
        f"| streamed, first tenth of the file (cut short) | {part['steps']:,} | {part['messages']:,} | {part['peak_mib']} MiB | {part['wall_s']} s |",
        f"| streamed, whole file | {whole['steps']:,} | {whole['messages']:,} | {whole['peak_mib']} MiB | {whole['wall_s']} s |",
        f"| every message held (read_recording, as before) | | {held['messages']:,} | {held['peak_mib']} MiB | {held['wall_s']} s |",
        "",
        f"Whole / first tenth, streamed: **{s['streamed_ratio']}**. Above the peak the imports alone reach: {s['streamed_growth_mib']} MiB streamed, "
        f"{s['held_growth_mib']} MiB holding every message. What still grows with the run is the summary itself "
        "(J and the poses of every step, which summary.json lists), not the messages.",
        "",
    ]
    return "\n".join(lines)


def write_report(out: Path) -> None:
    """Rewrite ``out/memory.md`` from ``out/memory.json`` (no measuring)."""
    (out / "memory.md").write_text(_report(json.loads((out / "memory.json").read_text())))


def run(*, iterations: int = 20_000, mark: int = 2_000, flood_states: int = 600, flood_iterations: int = 1500, out: str, command: str) -> dict[str, Any]:
    """Measure everything and write ``out/memory.json`` and ``out/memory.md``."""
    dest = Path(out)
    dest.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as tmp:
        work = Path(tmp)
        print(f"flood: {flood_states} far-future states into a {flood_iterations}-step run (and one undisturbed)", file=sys.stderr)
        f = flood(states=flood_states, iterations=flood_iterations, out=work)
        print(f"long: a {iterations}-step run", file=sys.stderr)
        lr, mcap = long_run(iterations=iterations, mark=mark, out=work)
        print("summary building", file=sys.stderr)
        s = summary_peaks(mcap, iterations=iterations)
    result = {
        "command": command,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "date": time.strftime("%Y-%m-%d"),
        "wall_s": round(time.perf_counter() - t0, 1),
        "flood": f,
        "long": lr,
        "summary": s,
    }
    (dest / "memory.json").write_text(json.dumps(result, indent=1))
    (dest / "memory.md").write_text(_report(result))
    print(f"wrote {dest / 'memory.json'} and {dest / 'memory.md'}")
    return result
