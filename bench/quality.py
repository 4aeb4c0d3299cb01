"""Coverage quality: CAO, SPSA, hybrid and the naive baseline against an offline oracle.

Every built-in scenario, seeds 1..5 from the scenario's own starts, without
and with sensor noise (pose 0.05 m, range 0.05 m). Each run is the simulator's
loop (:func:`run_loop`, the same steps as ``swarm sim``) with the method's
optimizer; J_true is the noiseless J of the robots' true positions. Step n is
the n-th iteration of the loop (n = 1..K): its J is measured after n - 1 moves.
Per (scenario, noise, method) the JSON keeps each seed's figures and their
median and min-max spread; the markdown and the figure are made from the JSON.
The oracle (:mod:`bench.oracle`) knows the map; J / oracle compares a
controller's final J with the oracle's configuration.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import platform
import statistics
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.oracle import oracle
from swarm.app.sim import SimResult, simulate, true_coverage
from swarm.domain.clock import Clock
from swarm.domain.scenario import Scenario, SensorSettings, builtin_names, load_scenario

__all__ = [
    "METHODS",
    "NOISE",
    "run_loop",
    "make_scenario",
    "steps_to_fraction",
    "spread",
    "checkpoints",
    "run",
    "markdown",
    "plot",
]

METHODS = ("cao", "spsa", "hybrid", "baseline")
NOISE = {"noiseless": SensorSettings(0.0, 0.0), "noisy": SensorSettings(0.05, 0.05)}  # pose, range std, metres
SEEDS = (1, 2, 3, 4, 5)
ITERATIONS = 500
ORACLE = {"restarts": 6, "points": 900}
#: ``run`` keywords for ``--quick``.
QUICK: dict[str, Any] = {"scenarios": ("convex",), "seeds": (1, 2), "iterations": 150, "oracle_settings": {"restarts": 1, "points": 300}}
CURVE_STRIDE = 5  # steps between stored curve points


def make_scenario(name: str, *, noise: str, seed: int, iterations: int) -> Scenario:
    """Built-in scenario ``name`` with the given noise setting, seed and iterations."""
    sc = dataclasses.replace(load_scenario(name), sensor=NOISE[noise])
    return sc.replace(seed=seed, iterations=iterations)


def run_loop(scenario: Scenario, method: str, *, clock: Clock | None = None) -> SimResult:
    """:func:`swarm.app.sim.simulate` with optimizer ``method`` (any of swarm.domain.scenario.ALGORITHMS)."""
    return simulate(scenario.replace(algorithm=method), clock=clock)


# --- statistics ----------------------------------------------------------------------


def steps_to_fraction(curve: Sequence[float], fraction: float = 0.95) -> int:
    """The first step n (1-based) whose J reaches ``fraction`` of the curve's final J."""
    target = fraction * curve[-1]
    return next(n for n, J in enumerate(curve, start=1) if J >= target)


def spread(values: Iterable[float]) -> dict[str, float]:
    """Median and min-max of ``values``."""
    v = [float(x) for x in values]
    return {"median": statistics.median(v), "min": min(v), "max": max(v)}


def checkpoints(iterations: int) -> list[int]:
    """Steps at which J is reported: K/5, 3K/5 and K (100, 300, 500 for K = 500)."""
    return sorted({max(1, iterations // 5), max(1, 3 * iterations // 5), iterations})


# --- the tasks (run in worker processes) ----------------------------------------------


def _oracle_task(name: str, settings: dict[str, Any]) -> dict[str, Any]:
    cpu = time.process_time()
    sc = load_scenario(name)
    world = sc.world()
    res = oracle(world, sc.ranges, sc.radius, **settings)
    return {
        "J": res.J,
        "positions": res.positions.tolist(),
        "upper_bound": res.upper_bound,
        "start_J": true_coverage(world, sc.starts, sc.ranges),
        "free_area": world.area,
        "restarts": res.restarts,
        "evaluations": res.evaluations,
        "wall_s": res.wall_s,
        "cpu_s": time.process_time() - cpu,
    }


def _run_task(name: str, noise: str, method: str, seed: int, iterations: int) -> dict[str, Any]:
    cpu = time.process_time()
    res = run_loop(make_scenario(name, noise=noise, seed=seed, iterations=iterations), method)
    return {"J_true": res.J_true, "distance": float(sum(res.distance)), "wall_s": res.wall_s, "cpu_s": time.process_time() - cpu}


def _task(job: tuple[Any, ...]) -> tuple[tuple[Any, ...], dict[str, Any]]:
    kind, *args = job
    return job, (_oracle_task(*args) if kind == "oracle" else _run_task(*args))


# --- the benchmark ---------------------------------------------------------------------


def _machine() -> dict[str, Any]:
    return {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(), "processor": platform.machine()}


def run(
    *,
    scenarios: Sequence[str] | None = None,
    seeds: Sequence[int] = SEEDS,
    iterations: int = ITERATIONS,
    noises: Sequence[str] = tuple(NOISE),
    methods: Sequence[str] = METHODS,
    oracle_settings: dict[str, Any] | None = None,
    workers: int = 2,
    out: str | Path = "bench/results",
    command: str = "python -m bench quality",
) -> dict[str, Any]:
    """Run every (scenario, noise, method, seed), write quality.json, quality.md and quality_curves.png."""
    t0 = time.perf_counter()
    scenarios = list(scenarios or builtin_names())
    oracle_settings = dict(ORACLE if oracle_settings is None else oracle_settings)
    jobs: list[tuple[Any, ...]] = [("oracle", s, oracle_settings) for s in scenarios]
    # Noisy runs cost about twice as much (J_true is computed apart): start them first.
    jobs += [("run", s, n, m, seed, iterations) for n in reversed(list(noises)) for s in scenarios for m in methods for seed in seeds]
    done: dict[tuple[Any, ...], dict[str, Any]] = {}

    def record(job: tuple[Any, ...], res: dict[str, Any]) -> None:
        done[job[:-1] if job[0] == "oracle" else job] = res
        what = f"oracle {job[1]}: J {res['J']:.4f}" if job[0] == "oracle" else f"{job[1]} {job[2]} {job[3]} seed {job[4]}: J_true {res['J_true'][-1]:.4f}"
        print(f"[{len(done)}/{len(jobs)} {time.perf_counter() - t0:6.0f} s] {what} ({res['wall_s']:.1f} s, CPU {res['cpu_s']:.1f} s)", file=sys.stderr, flush=True)

    if workers <= 1:
        for job in jobs:
            record(*_task(job))
    else:
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            for job, res in pool.imap_unordered(_task, jobs):
                record(job, res)

    marks = checkpoints(iterations)
    curve_steps = sorted({*range(CURVE_STRIDE, iterations + 1, CURVE_STRIDE), 1, iterations})
    results: dict[str, Any] = {
        "command": command,
        "machine": _machine(),
        "workers": max(1, workers),
        "settings": {
            "scenarios": scenarios,
            "seeds": list(seeds),
            "iterations": iterations,
            "checkpoints": marks,
            "noise": {n: dataclasses.asdict(NOISE[n]) for n in noises},
            "methods": list(methods),
            "oracle": oracle_settings,
        },
        "oracle": {s: done[("oracle", s)] for s in scenarios},
        "rows": [],
        "curves": {n: {s: {} for s in scenarios} for n in noises},
    }
    for n in noises:
        for s in scenarios:
            J_oracle = done[("oracle", s)]["J"]
            for m in methods:
                runs = [done[("run", s, n, m, seed, iterations)] for seed in seeds]
                curves = np.array([r["J_true"] for r in runs])  # (seeds, K)
                per_seed: dict[str, list[float]] = {f"J_true@{c}": curves[:, c - 1].tolist() for c in marks}
                per_seed["J/oracle"] = (curves[:, -1] / J_oracle).tolist()
                per_seed["steps_to_95%"] = [float(steps_to_fraction(c)) for c in curves]
                per_seed["distance_m"] = [r["distance"] for r in runs]
                results["rows"].append(
                    {
                        "scenario": s,
                        "noise": n,
                        "method": m,
                        "seeds": list(seeds),
                        "per_seed": per_seed,
                        "summary": {k: spread(v) for k, v in per_seed.items()},
                    }
                )
                idx = np.array(curve_steps) - 1
                results["curves"][n][s][m] = {
                    "steps": curve_steps,
                    "median": np.round(np.median(curves, axis=0)[idx], 5).tolist(),
                    "min": np.round(curves.min(axis=0)[idx], 5).tolist(),
                    "max": np.round(curves.max(axis=0)[idx], 5).tolist(),
                }
    results["wall_s"] = time.perf_counter() - t0
    results["cpu_s"] = sum(r["cpu_s"] for r in done.values())  # in the tasks, whichever process ran them
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "quality.json").write_text(json.dumps(results, indent=1))
    (out_dir / "quality.md").write_text(markdown(results))
    plot(results, out_dir / "quality_curves.png")
    print(f"wrote {out_dir / 'quality.json'}, quality.md and quality_curves.png in {results['wall_s']:.0f} s", file=sys.stderr)
    return results


# --- reports, from the JSON only --------------------------------------------------------


def _cell(s: dict[str, float], fmt: str = ".3f") -> str:
    return f"{s['median']:{fmt}} ({s['min']:{fmt}}–{s['max']:{fmt}})"


def markdown(results: dict[str, Any]) -> str:
    """The report as markdown tables, from a :func:`run` result (or its JSON)."""
    m, st = results["machine"], results["settings"]
    marks = st["checkpoints"]
    K = st["iterations"]
    noise = "; ".join(f"{n} pose {v['pose_noise']} m, range {v['range_noise']} m" for n, v in st["noise"].items())
    lines = [
        f"Generated by `{results['command']}` on {m['platform']} ({m['cpus']} CPUs, {m['processor']}, Python {m['python']}) "
        f"in {results['wall_s']:.0f} s wall ({results['cpu_s']:.0f} s of CPU in the runs and the oracle, "
        f"{results['workers']} worker processes); written by bench/quality.py from quality.json, do not edit.",
        "",
        f"Seeds {', '.join(map(str, st['seeds']))} from each scenario's starts, {K} steps. "
        f"Noise: {noise}. "
        "J_true is the noiseless J of the true positions; step n is the n-th iteration (after n - 1 moves). "
        "Cells: median over seeds (min–max). J / oracle divides the final J_true by the oracle's J; "
        "steps to 95% is the first step reaching 95% of the run's own final J_true; distance is summed over robots.",
        "",
        f"Oracle (offline, knows the map; restarts {st['oracle'].get('restarts')}, lattice {st['oracle'].get('points')} points):",
        "",
        "| scenario | start J | oracle J | upper bound | oracle / bound | evaluations | oracle s |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for s, o in results["oracle"].items():
        lines.append(
            f"| {s} | {o['start_J']:.3f} | {o['J']:.4f} | {o['upper_bound']:.4f} | {o['J'] / o['upper_bound']:.3f} | {o['evaluations']} | {o['wall_s']:.1f} |"
        )
    methods = st["methods"]
    rows = {(r["scenario"], r["noise"], r["method"]): r for r in results["rows"]}
    for n in st["noise"]:
        lines += ["", f"J / oracle at step {K}, {n}, median (min–max):", "", "| scenario | " + " | ".join(methods) + " |", "|---|" + "---:|" * len(methods)]
        for s in st["scenarios"]:
            lines.append(f"| {s} | " + " | ".join(_cell(rows[(s, n, mt)]["summary"]["J/oracle"]) for mt in methods) + " |")
    for n in st["noise"]:
        head = " | ".join(f"J_true@{c}" for c in marks)
        lines += [
            "",
            f"All figures, {n}:",
            "",
            f"| scenario | method | {head} | J / oracle | steps to 95% | distance m |",
            "|---|---|" + "---:|" * (len(marks) + 3),
        ]
        for s in st["scenarios"]:
            for mt in methods:
                sm = rows[(s, n, mt)]["summary"]
                cells = [_cell(sm[f"J_true@{c}"]) for c in marks] + [_cell(sm["J/oracle"]), _cell(sm["steps_to_95%"], ".0f"), _cell(sm["distance_m"], ".1f")]
                lines.append(f"| {s} | {mt} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(results: dict[str, Any], path: str | Path, *, noise: str = "noiseless") -> None:
    """J_true against step per scenario: median line and min-max band per method, oracle dashed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    scenarios = results["settings"]["scenarios"]
    cols = min(3, len(scenarios))
    rows = -(-len(scenarios) // cols)
    fig = Figure(figsize=(4.2 * cols, 3.3 * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, s in zip(axes, scenarios):
        for mt, c in results["curves"][noise][s].items():
            (line,) = ax.plot(c["steps"], c["median"], label=mt, lw=1.4)
            ax.fill_between(c["steps"], c["min"], c["max"], color=line.get_color(), alpha=0.2, lw=0)
        o = results["oracle"][s]
        ax.axhline(o["J"], color="k", ls="--", lw=1, label="oracle")
        ax.axhline(o["upper_bound"], color="0.5", ls=":", lw=1, label="upper bound")
        ax.set_title(s)
        ax.set_xlabel("step")
        ax.set_ylabel("J_true")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    for ax in axes[len(scenarios) :]:
        ax.axis("off")
    axes[0].legend(loc="lower right", fontsize=7)
    st = results["settings"]
    fig.suptitle(f"J_true, {noise}: median and min–max over seeds {', '.join(map(str, st['seeds']))}", fontsize=10)
    fig.savefig(path, dpi=110)
