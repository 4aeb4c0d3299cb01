"""Runtime cost: ``swarm run`` against ``swarm sim`` on the same scenario and seed, and scaling.

Per-step loop time is the wall time of the step loop divided by the steps
(start-up excluded); start-up is from launch to the coordinator's ready. Each
figure comes from one run on this machine; compare the ratios, not absolute
times from different runs.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.scenarios import scattered
from swarm.launcher import Launcher
from swarm.scenario import load_scenario
from swarm.sim import simulate


def _machine() -> dict[str, Any]:
    return {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(), "processor": platform.machine()}


def _run_swarm(ref: str, iterations: int, out: Path) -> dict[str, Any]:
    sc = load_scenario(ref).replace(iterations=iterations)
    t0 = time.perf_counter()
    launcher = Launcher(ref, sc, out, step_timeout=120.0, startup_timeout=300.0)
    try:
        launcher.start()
        startup = time.perf_counter() - t0
        summary = launcher.wait()
    finally:
        launcher.stop()
    return {"startup_s": startup, "loop_s": summary["loop_s"], "per_step_ms": 1e3 * summary["loop_s"] / iterations, "J": summary["J"]}


def run(*, robots: list[int], iterations: int, out: str) -> dict[str, Any]:
    results: dict[str, Any] = {"machine": _machine(), "iterations": iterations, "command": " ".join(["python -m bench", *sys.argv[1:]])}
    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = Path(tmp)
        # 1. run vs sim, same scenario and seed.
        rows = []
        for ref in ("convex", "obstacles5"):
            sim = simulate(load_scenario(ref).replace(iterations=iterations))
            dist = _run_swarm(ref, iterations, tmpdir / f"{ref}-run")
            same = dist["J"] == sim.J
            rows.append(
                {
                    "scenario": ref,
                    "sim_per_step_ms": 1e3 * sim.loop_s / iterations,
                    "run_per_step_ms": dist["per_step_ms"],
                    "ratio": dist["per_step_ms"] / (1e3 * sim.loop_s / iterations),
                    "run_startup_s": dist["startup_s"],
                    "identical_J": same,
                }
            )
            print(f"{ref}: sim {rows[-1]['sim_per_step_ms']:.2f} ms/step, run {rows[-1]['run_per_step_ms']:.2f} ms/step (x{rows[-1]['ratio']:.2f}), identical J: {same}", file=sys.stderr)
        results["run_vs_sim"] = rows
        # 2. scaling with robot processes on a generated 60 m x 60 m scenario.
        scale = []
        for m in robots:
            path = tmpdir / f"scattered{m}.toml"
            path.write_text(scattered(m))
            sim = simulate(load_scenario(str(path)).replace(iterations=iterations))
            dist = _run_swarm(str(path), iterations, tmpdir / f"scale{m}")
            scale.append(
                {
                    "robots": m,
                    "processes": m + 2,
                    "sim_per_step_ms": 1e3 * sim.loop_s / iterations,
                    "run_per_step_ms": dist["per_step_ms"],
                    "ratio": dist["per_step_ms"] / (1e3 * sim.loop_s / iterations),
                    "run_startup_s": dist["startup_s"],
                }
            )
            print(f"{m} robots: sim {scale[-1]['sim_per_step_ms']:.2f} ms/step, run {scale[-1]['run_per_step_ms']:.2f} ms/step, start-up {dist['startup_s']:.1f} s", file=sys.stderr)
        results["scaling"] = scale
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "runtime.json").write_text(json.dumps(results, indent=1))
    (out_dir / "runtime.md").write_text(markdown(results))
    print(f"wrote {out_dir / 'runtime.json'} and {out_dir / 'runtime.md'}", file=sys.stderr)
    return results


def markdown(results: dict[str, Any]) -> str:
    m = results["machine"]
    lines = [
        f"Measured by `{results['command']}` on {m['cpus']} CPUs ({m['processor']}, Python {m['python']}), {results['iterations']} steps per run.",
        "",
        "| scenario | sim ms/step | run ms/step | run / sim | run start-up s | same J |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for r in results["run_vs_sim"]:
        lines.append(f"| {r['scenario']} | {r['sim_per_step_ms']:.2f} | {r['run_per_step_ms']:.2f} | {r['ratio']:.2f} | {r['run_startup_s']:.1f} | {'yes' if r['identical_J'] else 'NO'} |")
    lines += ["", "| robots | processes | sim ms/step | run ms/step | run / sim | start-up s |", "|---:|---:|---:|---:|---:|---:|"]
    for r in results["scaling"]:
        lines.append(f"| {r['robots']} | {r['processes']} | {r['sim_per_step_ms']:.2f} | {r['run_per_step_ms']:.2f} | {r['ratio']:.2f} | {r['run_startup_s']:.1f} |")
    return "\n".join(lines) + "\n"
