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

The pieces: this module runs the benchmark; :mod:`bench.procwatch` reads /proc,
:mod:`bench.breakdown` reads the recordings, :mod:`bench.runtime_report` writes
the report.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench import pieces, pingpong
from bench.breakdown import breakdown, diagnose, timeline
from bench.pingpong import percentile
from bench.procwatch import ProcWatch, machine_busy_s
from bench.runtime_report import markdown
from bench.scenarios import scattered
from swarm.app.launcher import Launcher
from swarm.app.sim import simulate
from swarm.domain.errors import SwarmError
from swarm.domain.scenario import Scenario, load_scenario

__all__ = ["run", "RUN_VS_SIM"]

RUN_VS_SIM = ("convex", "obstacles5")


def _machine() -> dict[str, Any]:
    return {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.machine(),
        "mem_gib": round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1) if hasattr(os, "sysconf") else None,
    }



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


def _run_swarm(
    ref: str, sc: Scenario, out: Path, *, step_timeout: float, startup_timeout: float, secure: Path | None = None, topology: str = "router"
) -> dict[str, Any]:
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

    launcher = Launcher(ref, sc, out, step_timeout=step_timeout, startup_timeout=startup_timeout, progress=progress, warn=warn, secure=secure, topology=topology)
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



# --- the benchmark --------------------------------------------------------------------------


def _sim(sc: Scenario) -> tuple[Any, float, float]:
    """``swarm sim`` of ``sc``: the result, mean and median ms per step (from the per-step progress ticks)."""
    ticks: list[int] = []
    t1 = time.perf_counter_ns()
    sim = simulate(sc, progress=lambda k, K, J: ticks.append(time.perf_counter_ns()))
    steps_ms = np.diff([t1, *ticks]) / 1e6
    return sim, 1e3 * sim.loop_s / sc.optimizer.iterations, percentile(steps_ms, 50)


def _measure(
    ref: str, sc: Scenario, out: Path, *, step_timeout: float, startup_timeout: float, retries: int = 1, secure_too: bool = False, topology: str = "router"
) -> dict[str, Any]:
    """sim then run on the same scenario and seed, plus the breakdown; one retry if a child was killed from outside.

    secure_too: also the same run under mutual TLS and access control (``row["secure"]``).
    topology: ``swarm run --topology`` (router: the hub routes, children are its clients; mesh: all peers).
    """
    t0 = time.perf_counter()
    sim, sim_ms, sim_median = _sim(sc)
    attempts = []
    for attempt in range(retries + 1):
        dist = _run_swarm(ref, sc, out / f"attempt{attempt}", step_timeout=step_timeout, startup_timeout=startup_timeout, topology=topology)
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
        "topology": topology,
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
    if secure_too and dist["ok"]:
        # The same run with mutual TLS and access control, as 'swarm run' does by default.
        from swarm.app.certs import generate

        certs = generate(out / "certs", list(sc.ids)).ca.parent
        sec = _run_swarm(ref, sc, out / "secure", step_timeout=step_timeout, startup_timeout=startup_timeout, secure=certs, topology=topology)
        if sec["ok"]:
            sb = breakdown(out / "secure" / "run.mcap", sc)
            row["secure"] = {"per_step_ms": sec["per_step_ms"], "per_step_ms_median": sb["wall_ms_median"], "startup_s": sec.get("startup_s"), "identical_J": sec["J"] == sim.J}
        else:
            row["secure"] = {"error": sec.get("error")}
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
    topologies: Sequence[str] = ("router", "mesh"),
) -> dict[str, Any]:
    """Measure everything and write ``out/runtime.json`` and ``out/runtime.md``."""
    unknown = [t for t in topologies if t not in ("router", "mesh")]
    if unknown or not topologies:
        raise SystemExit(f"bench runtime: --topologies {','.join(topologies)}: each must be router or mesh")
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
            row = _measure(ref, sc, work / ref, step_timeout=step_timeout, startup_timeout=startup_timeout, secure_too=True)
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
            for topology in topologies:
                row = _measure(str(path), sc, work / f"scale{m}-{topology}", step_timeout=step_timeout, startup_timeout=startup_timeout, topology=topology)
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
        return f"{row['scenario']} ({row['robots']} robots, {row.get('topology', 'mesh')}): FAILED: {row['error']}"
    return (
        f"{row['scenario']} ({row['robots']} robots, {row.get('topology', 'mesh')}): sim {row['sim_per_step_ms']:.1f} ms/step, run {row['run_per_step_ms']:.1f} ms/step "
        f"(x{row['ratio']:.2f}), start-up {row['run_startup_s']:.1f} s, identical J: {row['identical_J']}"
    )
