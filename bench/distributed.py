"""Distributed against centralized: every robot deciding its own moves vs one coordinator deciding all.

Two parts, one report (``distributed.json``, ``distributed.md``, ``distributed.png``):

* quality, in this machine's worker processes, deterministic and noiseless:
  ``simulate_distributed`` (each robot runs CAO on its own share, with trips
  out of a settled place in teams of at most 8: what
  ``swarm run --distributed --lockstep`` does bit for bit) against
  ``simulate`` with the coordinator's CAO and with ``explore`` (the project's
  default and strongest centralized controller), on the 29 environments of the
  quality benchmark (3-8 robots, seeds 1 and 2) and on generated teams of 16-128
  robots (``bench.scenarios.scattered``, the 60 m x 60 m map of the runtime
  benchmark, seed 1). J at step n is the n-th iteration's (after n - 1 moves),
  as in bench/quality.py. The report divides distributed J by centralized-CAO J.
* runtime, real processes over Zenoh on loopback: one ``swarm run --distributed``
  (not lockstep: each robot goes at its own pace) and one centralized CAO
  ``swarm run`` per team size. Steps/s per robot (distributed: from the recorded
  receive times of each robot's decisions; centralized: steps / loop time, the
  team's one pace), robot CPU per robot per step and the swarm's memory from
  /proc (:class:`bench.procwatch.ProcWatch`), final J, completed or why not.

The markdown and the figure are made from the JSON only (``--redraw``).

Cost, from 100-step probes on 2 cores (not a full run): the distributed
simulation grows as M^2 with an unlimited communication radius (every robot
unions every neighbour's polygon), about 3-4 s a step at 128 robots, so that
one run takes about 30 min; explore on 128 robots would take as long again and
is skipped (``--explore-max-robots``). The whole default benchmark is about
40-45 min; ``--teams 16,32,64`` about 25 min. ``--quick`` takes about 15 s.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import shutil
import statistics
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.procwatch import ProcWatch
from bench.quality import NOISE, default_environments, environment, family_of
from bench.runtime import _machine, _signal_name
from bench.scenarios import scattered
from logs.reader import Recording, read_recording
from logs.replay import decode_recorded, parse_run
from swarm.app.launcher import Launcher
from swarm.app.sim import simulate, simulate_distributed
from swarm.domain.errors import SwarmError
from swarm.domain.geometry import coverage
from swarm.domain.scenario import Scenario, load_scenario, parse_scenario
from transport.messages import Decision

__all__ = ["METHODS", "QUICK", "run", "summarize", "markdown", "plot", "redraw", "decision_pace", "monitor_check", "make_parser", "main"]

DISTRIBUTED = "distributed-cao"
METHODS = (DISTRIBUTED, "cao", "explore")  # the ratio is always distributed / cao; explore is a reference column
ITERATIONS = 500
SEEDS = (1, 2)
TEAMS = (16, 32, 64, 128)
EXPLORE_MAX_ROBOTS = 64  # explore on 128 robots costs about 4 s a step in one process: 35 min alone
RUNTIME_ITERATIONS = 60
CURVE_STRIDE = 5
SMALL_TOLERANCE = 0.95  # goal: distributed J >= 95% of centralized CAO J on the small teams
BIG_TEAM = 32  # goal: distributed J > centralized CAO J from this many robots up
#: ``run`` keywords for ``--quick``.
QUICK: dict[str, Any] = {"environments": ("convex", "office100"), "seeds": (1,), "iterations": 60, "teams": (16,), "runtime_iterations": 20}


def checkpoints(iterations: int) -> list[int]:
    """Steps at which J is reported: 3K/5 and K (300 and 500 for K = 500)."""
    return sorted({max(1, 3 * iterations // 5), iterations})


def _team(name: str) -> int | None:
    return int(name[len("scattered") :]) if name.startswith("scattered") and name[len("scattered") :].isdigit() else None


def _family(name: str) -> str:
    return "teams" if _team(name) is not None else family_of(name)


def _scenario(name: str) -> Scenario:
    """A quality-benchmark environment, or ``scatteredM``: the runtime benchmark's generated team of M robots."""
    m = _team(name)
    sc = parse_scenario(scattered(m), source=f"scattered({m})", default_name=name) if m is not None else environment(name)
    return dataclasses.replace(sc, sensor=NOISE["noiseless"])


# --- quality: one in-process simulation per task ---------------------------------------------


def _sim_task(job: tuple[str, str, int, int]) -> tuple[tuple[str, str, int, int], dict[str, Any]]:
    name, method, seed, iterations = job
    cpu = time.process_time()
    sc = _scenario(name).replace(algorithm="cao" if method == DISTRIBUTED else method, iterations=iterations, seed=seed)
    res = (simulate_distributed if method == DISTRIBUTED else simulate)(sc)
    steps = sorted({1, *range(CURVE_STRIDE, iterations + 1, CURVE_STRIDE), iterations})
    return job, {
        "environment": name,
        "family": _family(name),
        "robots": len(sc.robots),
        "method": method,
        "seed": seed,
        **{f"J@{c}": res.J_true[c - 1] for c in checkpoints(iterations)},
        "curve": {"steps": steps, "J": [round(res.J_true[k - 1], 5) for k in steps]},
        "comm_radius_m": None if math.isinf(sc.comm_radius) else sc.comm_radius,  # None: every robot hears every other
        "loop_s": res.loop_s,
        "cpu_s": time.process_time() - cpu,
    }


def _quality(names: Sequence[str], seeds: Sequence[int], iterations: int, *, explore_max_robots: int, workers: int, t0: float) -> list[dict[str, Any]]:
    """Every (environment, method, seed); the costliest first (distributed CAO grows as M^2: every robot unions its neighbours)."""
    jobs = []
    for name in names:
        m = _team(name)
        for method in METHODS:
            if method == "explore" and m is not None and m > explore_max_robots:
                continue
            jobs += [(name, method, s, iterations) for s in (seeds if m is None else seeds[:1])]
    cost = {DISTRIBUTED: 2.0, "explore": 1.0, "cao": 0.05}
    jobs.sort(key=lambda j: -((_team(j[0]) or 8) ** 2) * cost[j[1]])
    rows: list[dict[str, Any]] = []

    def record(job: tuple[str, str, int, int], res: dict[str, Any]) -> None:
        rows.append(res)
        print(f"[{len(rows)}/{len(jobs)} {time.perf_counter() - t0:6.0f} s] {job[0]} {job[1]} seed {job[2]}: J@{iterations} {res[f'J@{iterations}']:.4f} (CPU {res['cpu_s']:.1f} s)", file=sys.stderr, flush=True)

    if workers <= 1:
        for job in jobs:
            record(*_sim_task(job))
    else:
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            for job, res in pool.imap_unordered(_sim_task, jobs):
                record(job, res)
    order = {n: i for i, n in enumerate(names)}
    return sorted(rows, key=lambda r: (order[r["environment"]], METHODS.index(r["method"]), r["seed"]))


# --- runtime: real processes --------------------------------------------------------------


def _launch(ref: str, sc: Scenario, out: Path, *, distributed: bool, step_timeout: float, startup_timeout: float) -> dict[str, Any]:
    """One ``swarm run`` (``--distributed`` or not) under /proc polling; a failed run is described, never raised.

    Mirrors ``bench.runtime._run_swarm`` (which has no distributed switch): marks
    "launch", "ready", "first" (step 0's J seen) and "last" (one of the last two steps').
    """
    res: dict[str, Any] = {"ok": False}
    watch: ProcWatch | None = None

    def progress(step: int, total: int, J: float, text: str) -> None:
        if watch is not None and step == 0:
            watch.mark("first", rollup=False)
        elif watch is not None and step >= total - 2:
            watch.mark("last", rollup=False)

    def warn(msg: str) -> None:
        res.setdefault("warnings", []).append(msg)
        print(f"  {sc.name}: launcher warning: {msg}", file=sys.stderr)

    launcher = Launcher(ref, sc, out, distributed=distributed, lockstep=False, step_timeout=step_timeout, startup_timeout=startup_timeout, progress=progress, warn=warn)
    t0 = time.perf_counter()
    watch = ProcWatch(launcher)
    watch.mark("launch")
    with watch:
        try:
            launcher.start()
            res["startup_s"] = time.perf_counter() - t0
            watch.mark("ready")
            summary = launcher.wait()
            res.update(ok=True, loop_s=summary["loop_s"], J=summary["J"])
        except (SwarmError, OSError) as exc:
            res["error"] = f"{type(exc).__name__}: {exc}"
            res["failed_after_s"] = time.perf_counter() - t0
            res["exited_early"] = [
                {"role": c.role, "id": c.id, "status": c.proc.returncode, "how": _signal_name(c.proc.returncode)}
                for c in launcher.children
                if c.proc is not None and c.proc.poll() is not None
            ]
        finally:
            launcher.stop()
            watch.poll()
    res["memory"] = watch.memory()
    res["cpu_loop"] = watch.cpu("first", "last")
    res["mcap"] = launcher.mcap_path
    return res


def decision_pace(rec: Recording | Path) -> dict[str, dict[str, float]]:
    """Per robot id: its decisions recorded (one per step) and its own pace, steps/s, from the receive times of its first and last."""
    times: dict[str, dict[int, int]] = {}  # robot id -> step -> log time, ns (the first recorded, as logs.replay.parse_run keeps)
    for m in (read_recording(rec) if isinstance(rec, Path) else rec).messages:
        msg = decode_recorded(m, Counter())
        if isinstance(msg, Decision):
            times.setdefault(msg.robot_id, {}).setdefault(msg.step, m.log_time)
    out = {}
    for rid, by_step in times.items():
        ts = [by_step[k] for k in sorted(by_step)]
        span_s = (ts[-1] - ts[0]) / 1e9
        out[rid] = {"decisions": float(len(ts)), "steps_per_s": (len(ts) - 1) / span_s if span_s > 0 else math.nan}
    return out


def monitor_check(rec: Recording, sc: Scenario) -> dict[str, Any]:
    """The monitor's J against the recorded states: the steps it measured without a state the recorder has, and the last step's J from all of them.

    The monitor publishes a step once every robot still up has reported it (or one
    is 5 steps ahead), so ``short_steps`` should stay empty; a robot that died with
    a state in flight is the one way in (this check is how that race was found).
    """
    log = parse_run(rec)
    short = {k: len(log.states.get(k, {})) - len(c.robot_ids) for k, c in sorted(log.coverage.items()) if len(c.robot_ids) < len(log.states.get(k, {}))}
    last = max(log.states, default=None)
    if last is None:
        return {"short_steps": short}
    have = log.states[last]
    team = [have[rid] for rid in sc.ids if rid in have]
    J = coverage([s.polygon for s in team], sc.mission().free_area, [s.pose for s in team])
    return {"short_steps": short, "last_step": last, "last_states": len(have), "last_J_all_states": J, "last_monitor_robots": len(log.coverage[last].robot_ids) if last in log.coverage else 0}


def _runtime_row(m: int, distributed: bool, iterations: int, work: Path, *, step_timeout: float, startup_timeout: float) -> dict[str, Any]:
    """One run of the scattered team of ``m`` robots, reduced to the report's figures."""
    path = work / f"scattered{m}.toml"
    path.write_text(scattered(m))
    sc = load_scenario(str(path)).replace(algorithm="cao", iterations=iterations, seed=1)
    mode = "distributed" if distributed else "centralized"
    out = work / f"{mode}{m}"
    res = _launch(str(path), sc, out, distributed=distributed, step_timeout=step_timeout, startup_timeout=startup_timeout)
    row: dict[str, Any] = {"robots": m, "mode": mode, "iterations": iterations, "ok": res["ok"], "startup_s": res.get("startup_s"), "memory": res["memory"]}
    cpu = res["cpu_loop"]
    if cpu is not None:
        steps = max(1, iterations - 1)  # the marks are at step 0's J and the last step's
        row["robot_cpu_ms_per_robot_step"] = 1e3 * cpu["robot_cores"] * cpu["wall_s"] / (m * steps)
        row["all_cpu_ms_per_step"] = 1e3 * (cpu["cores_busy"] + cpu["launcher_cores"]) * cpu["wall_s"] / steps
        row["cores_busy"] = cpu["cores_busy"]
    if res["ok"]:
        J = res["J"]
        row.update(loop_s=res["loop_s"], final_J=J[-1], steps_recorded=len(J), completed=len(J) == iterations, team_steps_per_s=iterations / res["loop_s"])
        if distributed:
            try:
                rec = read_recording(res["mcap"])
                check = monitor_check(rec, sc)
                row["monitor"] = {**check, "short_steps": len(check["short_steps"]), "states_left_out": sum(check["short_steps"].values())}
                pace = decision_pace(rec)
                rates = [p["steps_per_s"] for p in pace.values() if math.isfinite(p["steps_per_s"])]
                counts = [p["decisions"] for p in pace.values()]
                row["steps_per_s_per_robot"] = {"median": statistics.median(rates), "min": min(rates), "max": max(rates)} if rates else None
                row["decisions_per_robot"] = {"min": min(counts), "max": max(counts), "robots": len(pace)} if counts else None
            except (SwarmError, OSError, ValueError) as exc:
                row["pace_error"] = f"{type(exc).__name__}: {exc}"
        else:
            pace_c = iterations / res["loop_s"]
            row["steps_per_s_per_robot"] = {"median": pace_c, "min": pace_c, "max": pace_c}
    else:
        row.update({k: res.get(k) for k in ("error", "failed_after_s", "exited_early", "warnings")}, completed=False, kept=str(out))
    return row


def _line(row: dict[str, Any]) -> str:
    what = f"{row['mode']} {row['robots']} robots"
    if not row["ok"]:
        return f"{what}: FAILED: {row.get('error')}"
    pace = row.get("steps_per_s_per_robot") or {}
    mon = row.get("monitor") or {}
    left = f" (all last states: {mon['last_J_all_states']:.4f}; {mon['states_left_out']} states left out of the monitor's J)" if mon.get("states_left_out") else ""
    return f"{what}: {pace.get('median', math.nan):.2f} steps/s per robot, J {row['final_J']:.4f}{left}, start-up {row['startup_s']:.1f} s, completed {row['completed']}"


# --- the benchmark ------------------------------------------------------------------------


def run(
    *,
    environments: Sequence[str] | None = None,
    seeds: Sequence[int] = SEEDS,
    iterations: int = ITERATIONS,
    teams: Sequence[int] = TEAMS,
    explore_max_robots: int = EXPLORE_MAX_ROBOTS,
    runtime_iterations: int = RUNTIME_ITERATIONS,
    workers: int = 2,
    startup_timeout: float = 120.0,
    step_timeout: float = 60.0,
    keep: str | None = None,
    out: str | Path = "bench/results/local",
    command: str = "python -m bench distributed",
    runtime_only: bool = False,
) -> dict[str, Any]:
    """Quality (in-process sims) then runtime (process runs, one at a time); write distributed.json, .md and .png.

    ``runtime_only``: measure the runtime part again and keep the quality part of
    the ``distributed.json`` already in ``out`` (the simulations are deterministic
    and do not run the robot processes' code).
    """
    t0 = time.perf_counter()
    if runtime_only:
        return _runtime_again(Path(out), runtime_iterations=runtime_iterations, teams=teams, startup_timeout=startup_timeout, step_timeout=step_timeout, keep=keep, command=command)
    envs = list(environments or default_environments())
    for e in envs:
        family_of(e)  # an unknown name fails before any work
    names = [*envs, *(f"scattered{m}" for m in teams)]
    results: dict[str, Any] = {
        "command": command,
        "machine": _machine(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "workers": max(1, workers),
        "settings": {
            "environments": envs,
            "seeds": list(seeds),
            "team_seed": seeds[0],
            "iterations": iterations,
            "checkpoints": checkpoints(iterations),
            "teams": list(teams),
            "team_map": "bench.scenarios.scattered(M): 60 m x 60 m, 24 boxes, robots on a 1.2 m grid in a corner, range 6 m",
            "explore_max_robots": explore_max_robots,
            "runtime_iterations": runtime_iterations,
        },
    }
    results["quality"] = _quality(names, seeds, iterations, explore_max_robots=explore_max_robots, workers=workers, t0=t0)
    results["quality_wall_s"] = time.perf_counter() - t0
    results["runtime"], kept = _runtime(teams, runtime_iterations, startup_timeout=startup_timeout, step_timeout=step_timeout, keep=keep)
    if kept:
        results["kept_runs"] = kept
    results["wall_s"] = time.perf_counter() - t0
    results["cpu_s"] = sum(r["cpu_s"] for r in results["quality"])
    return _write(results, Path(out))


def _runtime(teams: Sequence[int], iterations: int, *, startup_timeout: float, step_timeout: float, keep: str | None) -> tuple[list[dict[str, Any]], str | None]:
    """The runtime rows, distributed then centralized per team size; and where the runs were kept, if they were."""
    work = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="bench-distributed-"))
    work.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    failed = False
    try:
        for m in teams:
            for distributed in (True, False):
                row = _runtime_row(m, distributed, iterations, work, step_timeout=step_timeout, startup_timeout=startup_timeout)
                rows.append(row)
                print(_line(row), file=sys.stderr, flush=True)
    finally:
        failed = any(not r["ok"] for r in rows)
        if not (keep or failed):
            shutil.rmtree(work, ignore_errors=True)
    return rows, (str(work) if keep or failed else None)


def _runtime_again(out_dir: Path, *, runtime_iterations: int, teams: Sequence[int], startup_timeout: float, step_timeout: float, keep: str | None, command: str) -> dict[str, Any]:
    path = out_dir / "distributed.json"
    try:
        results = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"python -m bench distributed --runtime-only: cannot read the quality part from {path}: {exc}") from exc
    t0 = time.perf_counter()
    results["runtime"], kept = _runtime(teams, runtime_iterations, startup_timeout=startup_timeout, step_timeout=step_timeout, keep=keep)
    results["settings"]["runtime_iterations"] = runtime_iterations
    results["runtime_measured"] = {"command": command, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "wall_s": time.perf_counter() - t0}
    if kept:
        results["kept_runs"] = kept
    return _write(results, out_dir)


def _write(results: dict[str, Any], out_dir: Path) -> dict[str, Any]:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "distributed.json").write_text(json.dumps(results, indent=1))
    redraw(out_dir)
    print(f"wrote {out_dir / 'distributed.json'}, distributed.md and distributed.png", file=sys.stderr)
    return results


def redraw(out_dir: str | Path) -> None:
    """distributed.md and distributed.png from the distributed.json in ``out_dir``."""
    out_dir = Path(out_dir)
    results = json.loads((out_dir / "distributed.json").read_text())
    (out_dir / "distributed.md").write_text(markdown(results))
    plot(results, out_dir / "distributed.png")


# --- statistics and the report, from the JSON only --------------------------------------


def _J(results: dict[str, Any]) -> dict[tuple[str, str, int], dict[str, Any]]:
    return {(r["environment"], r["method"], r["seed"]): r for r in results["quality"]}


def summarize(results: dict[str, Any]) -> dict[str, Any]:
    """Ratios distributed / centralized CAO (and / explore) at each checkpoint: per environment, per family, and the goals.

    Per environment: ratio per seed, then median and worst (min) over seeds.
    Per family: median over its environments of their medians, and the worst single run.
    """
    st = results["settings"]
    runs = _J(results)
    names = [*st["environments"], *(f"scattered{m}" for m in st["teams"])]
    envs: dict[str, dict[str, Any]] = {}
    for name in names:
        seeds = sorted(s for (n, mt, s) in runs if n == name and mt == DISTRIBUTED)
        row: dict[str, Any] = {"family": _family(name), "robots": runs[(name, DISTRIBUTED, seeds[0])]["robots"], "seeds": seeds}
        for c in st["checkpoints"]:
            for ref in ("cao", "explore"):
                ratios = [runs[(name, DISTRIBUTED, s)][f"J@{c}"] / runs[(name, ref, s)][f"J@{c}"] for s in seeds if (name, ref, s) in runs]
                row[f"{ref}@{c}"] = {"median": statistics.median(ratios), "worst": min(ratios)} if ratios else None
        envs[name] = row
    families: dict[str, dict[str, Any]] = {}
    for fam in ("built-in", "office", "hall", "building", "teams"):
        members = [n for n in names if envs[n]["family"] == fam]
        if not members:
            continue
        row = {"environments": len(members), "robots": [min(envs[n]["robots"] for n in members), max(envs[n]["robots"] for n in members)]}
        for c in st["checkpoints"]:
            for ref in ("cao", "explore"):
                have = [envs[n][f"{ref}@{c}"] for n in members if envs[n][f"{ref}@{c}"] is not None]
                row[f"{ref}@{c}"] = {"median": statistics.median(h["median"] for h in have), "worst": min(h["worst"] for h in have)} if have else None
        families[fam] = row
    K = st["iterations"]
    small = [n for n in names if envs[n]["family"] != "teams"]
    big = [n for n in names if envs[n]["family"] == "teams" and envs[n]["robots"] >= BIG_TEAM]
    miss_small = [n for n in small if envs[n][f"cao@{K}"]["median"] < SMALL_TOLERANCE]
    miss_big = [n for n in big if envs[n][f"cao@{K}"]["worst"] <= 1.0]
    goals = [
        {
            "goal": f"within 5% of centralized CAO J at step {K} on the small teams (distributed / centralized >= {SMALL_TOLERANCE}, median over seeds)",
            "environments": len(small), "met": len(small) - len(miss_small), "not_met": miss_small,
            "worst": min((envs[n][f"cao@{K}"]["worst"] for n in small), default=None),
        },
        {
            "goal": f"better than centralized CAO J at step {K} from {BIG_TEAM} robots up (distributed / centralized > 1)",
            "environments": len(big), "met": len(big) - len(miss_big), "not_met": miss_big,
            "worst": min((envs[n][f"cao@{K}"]["worst"] for n in big), default=None),
        },
    ]  # fmt: skip
    return {"environments": envs, "families": families, "goals": goals}


def _ratio(cell: dict[str, float] | None) -> str:
    return "–" if cell is None else f"{cell['median']:.3f} / {cell['worst']:.3f}"


def _num(value: Any, fmt: str = ".2f") -> str:
    return "–" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:{fmt}}"


def markdown(results: dict[str, Any]) -> str:
    """The report as markdown, from a :func:`run` result (or its JSON)."""
    m, st = results["machine"], results["settings"]
    K, marks = st["iterations"], st["checkpoints"]
    s = summarize(results)
    runs = _J(results)
    radii = {r.get("comm_radius_m") for r in results["quality"]}
    radius = "unlimited in every scenario here" if radii == {None} else "as each scenario sets it"
    lines = [
        f"Generated by `{results['command']}` on {m['platform']} ({m['cpus']} CPUs, {m['processor']}, Python {m['python']}) "
        f"in {results['wall_s']:.0f} s wall ({results['cpu_s']:.0f} s of CPU in the simulations, {results['workers']} worker processes); "
        "written by bench/distributed.py from distributed.json, do not edit.",
        "",
        f"Quality: noiseless in-process simulations, {K} steps; `{DISTRIBUTED}` is `simulate_distributed` (every robot runs CAO on its own share and, in teams of at most 8, "
        f"makes trips out of a place it has settled in; neighbours within the communication radius, {radius}; bit-identical to `swarm run --distributed --lockstep`), `cao` and `explore` are "
        f"`simulate` with the coordinator's optimizer. {len(st['environments'])} environments with seeds {', '.join(map(str, st['seeds']))}; "
        f"teams of {', '.join(map(str, st['teams']))} robots ({st['team_map']}) with seed {st['team_seed']}; explore on teams of at most "
        f"{st['explore_max_robots']} robots. Step n is the n-th iteration (after n - 1 moves). A ratio is distributed J / centralized J of the same seed.",
        "",
        "Goals:",
        "",
        "| goal | met in | worst ratio | not met in |",
        "|---|---:|---:|---|",
    ]
    for g in s["goals"]:
        lines.append(f"| {g['goal']} | {g['met']} of {g['environments']} | {_num(g['worst'], '.3f')} | {', '.join(g['not_met']) or '–'} |")
    head = " | ".join(f"/ {ref} @{c}" for c in marks for ref in ("cao", "explore"))
    lines += ["", "Distributed / centralized per family: median over environments (of the median over seeds) / worst single run:", ""]
    lines += [f"| family | environments | robots | {head} |", "|---|---:|---:|" + "---:|" * 2 * len(marks)]
    for fam, row in s["families"].items():
        cells = " | ".join(_ratio(row[f"{ref}@{c}"]) for c in marks for ref in ("cao", "explore"))
        lines.append(f"| {fam} | {row['environments']} | {row['robots'][0]}–{row['robots'][1]} | {cells} |")
    lines += ["", f"Per environment: J at step {K} (median over seeds), and the ratios (median / worst over seeds):", ""]
    lines += [f"| environment | robots | J {DISTRIBUTED} | J cao | J explore | {head} |", "|---|---:|---:|---:|---:|" + "---:|" * 2 * len(marks)]
    for name, row in s["environments"].items():
        Js = [statistics.median(runs[(name, mt, sd)][f"J@{K}"] for sd in row["seeds"]) if (name, mt, row["seeds"][0]) in runs else None for mt in METHODS]
        cells = " | ".join(_ratio(row[f"{ref}@{c}"]) for c in marks for ref in ("cao", "explore"))
        lines.append(f"| {name} | {row['robots']} | " + " | ".join(_num(j, ".4f") for j in Js) + f" | {cells} |")
    lines += [
        "",
        f"Runtime: real processes over Zenoh on loopback (router topology, in the clear), {st['runtime_iterations']} steps of CAO, seed 1, "
        "one run each, one after the other. Distributed: `swarm run --distributed` (not lockstep), each robot's pace from the recorded receive "
        "times of its decisions (median, min–max over robots); centralized: steps / loop time. CPU from /proc between step 0's J and the last "
        "step's: the robots' per robot per step, and every process's (launcher included) per step. Memory: the swarm's peak summed PSS. "
        "Final J is the coordinator's or the monitor's; for a distributed run also J of every recorded state of the last step, and the steps "
        "whose monitor J left out a state the recorder has (only a robot gone, or one 5 steps behind the fastest, is not waited for)."
        + (f" Runtime re-measured on its own (`--runtime-only`) at {results['runtime_measured']['started']}, after the quality part." if "runtime_measured" in results else ""),
        "",
        "| robots | mode | completed | steps/s per robot | team steps/s | robot CPU ms / robot / step | all CPU ms / step | PSS GiB | robot RSS MiB "
        "| start-up s | final J | J, all last states | steps short (states) |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results["runtime"]:
        pace = r.get("steps_per_s_per_robot")
        pace_s = "–" if not pace else f"{pace['median']:.2f}" + ("" if pace["min"] == pace["max"] else f" ({pace['min']:.2f}–{pace['max']:.2f})")
        done = "yes" if r.get("completed") else f"NO: {r.get('error') or 'steps missing'}"
        mem = r.get("memory") or {}
        mon = r.get("monitor") or {}
        short = f"{mon['short_steps']} ({mon['states_left_out']})" if "short_steps" in mon else "–"
        lines.append(
            f"| {r['robots']} | {r['mode']} | {done} | {pace_s} | {_num(r.get('team_steps_per_s'))} | {_num(r.get('robot_cpu_ms_per_robot_step'), '.1f')} "
            f"| {_num(r.get('all_cpu_ms_per_step'), '.0f')} | {_num(mem.get('pss_peak_gib'))} | {_num(mem.get('robot_hwm_mib_median'), '.0f')} "
            f"| {_num(r.get('startup_s'), '.1f')} | {_num(r.get('final_J'), '.4f')} | {_num(mon.get('last_J_all_states'), '.4f')} "
            f"| {short} |"
        )
    if results.get("kept_runs"):
        lines += ["", f"Recordings and logs kept in `{results['kept_runs']}`."]
    return "\n".join(lines) + "\n"


def plot(results: dict[str, Any], path: str | Path) -> None:
    """Left: J vs step of the 64-robot team (or the largest there is) for each method; right: distributed / CAO per family."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    st = results["settings"]
    K = st["iterations"]
    runs = _J(results)
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    left, right = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.3, 1]})
    teams = list(st["teams"])
    if teams:
        m = 64 if 64 in teams else max(teams)
        colours: dict[str, str] = {DISTRIBUTED: "tab:red", "cao": "tab:blue", "explore": "tab:green"}
        for mt in METHODS:
            r = runs.get((f"scattered{m}", mt, st["team_seed"]))
            if r is not None:
                left.plot(r["curve"]["steps"], r["curve"]["J"], label=mt if mt == DISTRIBUTED else f"centralized {mt}", color=colours[mt], lw=1.5)
        left.set_title(f"{m} robots (scattered{m}, seed {st['team_seed']})", fontsize=10)
        left.legend(loc="lower right", fontsize=8)
    left.set_xlabel("step")
    left.set_ylabel("J (noiseless)")
    left.grid(alpha=0.3)
    fams = summarize(results)["families"]
    x = np.arange(len(fams))
    med = [f[f"cao@{K}"]["median"] for f in fams.values()]
    worst = [f[f"cao@{K}"]["worst"] for f in fams.values()]
    right.bar(x, med, color="tab:red", alpha=0.7, label="median")
    right.scatter(x, worst, color="k", marker="v", zorder=3, label="worst run")
    right.axhline(1.0, color="k", lw=1)
    right.axhline(SMALL_TOLERANCE, color="0.4", lw=1, ls="--", label=f"{SMALL_TOLERANCE} (small-team goal)")
    right.set_xticks(x, list(fams))
    right.set_ylabel(f"distributed / centralized CAO J at step {K}")
    right.set_ylim(min(0.8, *worst) - 0.05 if worst else 0.8, max(1.1, *med) + 0.05 if med else 1.1)
    right.set_title("per family: median (bar), worst run (marker)", fontsize=10)
    right.legend(loc="best", fontsize=8)
    right.grid(alpha=0.3, axis="y")
    fig.savefig(path, dpi=110)


def _sizes(text: str) -> list[int]:
    """``"16,32"`` as [16, 32]; every size a positive integer."""
    try:
        sizes = [int(m) for m in text.split(",") if m.strip()]
    except ValueError:
        sizes = []
    if not sizes or any(m < 1 for m in sizes):
        raise argparse.ArgumentTypeError(f"{text!r}: comma-separated positive team sizes, e.g. 16,32")
    return sizes


def make_parser(add: Callable[..., argparse.ArgumentParser] | None = None) -> argparse.ArgumentParser:
    """The options of ``python -m bench distributed``; ``add``: a subparsers' ``add_parser`` (default: a parser of its own)."""
    help_ = "distributed (every robot decides) vs centralized CAO and explore: J on the quality environments and teams of 16-128, and steps/s, CPU and memory of real process runs"
    p = add("distributed", help=help_) if add is not None else argparse.ArgumentParser(prog="python -m bench distributed", description=help_)
    p.add_argument("--quick", action="store_true", help="convex and office100, seed 1, 60 steps; team of 16 only, 20 runtime steps (default --out bench/results/local/quick)")
    p.add_argument("--teams", metavar="M,M", type=_sizes, help=f"team sizes, for both parts (default {','.join(map(str, TEAMS))})")
    p.add_argument("--explore-max-robots", type=int, default=EXPLORE_MAX_ROBOTS, help=f"skip explore on larger teams (default {EXPLORE_MAX_ROBOTS}: 128 robots cost about 35 min)")
    p.add_argument("--iterations", type=int, default=None, help=f"steps of each process run (default {RUNTIME_ITERATIONS})")
    p.add_argument("--workers", type=int, default=2, help="worker processes for the simulations (default 2)")
    p.add_argument("--startup-timeout", type=float, default=120.0, help="seconds from launch to ready, per process run (default 120)")
    p.add_argument("--keep", default=None, metavar="DIR", help="keep every run's recording and logs here (default: kept only if a run fails)")
    p.add_argument("--runtime-only", action="store_true", help="measure the runtime part again, keeping the quality part of the distributed.json in --out")
    p.add_argument("--redraw", action="store_true", help="only rewrite distributed.md and distributed.png from the distributed.json in --out")
    p.add_argument("--out", default=None, help="output directory (default bench/results/local, or bench/results/local/quick)")
    return p


def main(args: argparse.Namespace, *, local: str, command: str) -> int:
    """Run what the parsed options of :func:`make_parser` ask for."""
    out = args.out or (f"{local}/quick" if args.quick else local)
    if args.redraw:
        redraw(out)
        print(f"wrote {out}/distributed.md and distributed.png from {out}/distributed.json", file=sys.stderr)
        return 0
    chosen: dict[str, Any] = dict(QUICK) if args.quick else {}
    if args.teams is not None:
        chosen["teams"] = args.teams
    if args.iterations is not None:
        chosen["runtime_iterations"] = args.iterations
    run(
        **chosen, explore_max_robots=args.explore_max_robots, workers=args.workers, startup_timeout=args.startup_timeout, keep=args.keep, out=out,
        command=command, runtime_only=args.runtime_only,
    )  # fmt: skip
    return 0

