"""Coverage quality: every controller against a strong offline oracle, on maps nobody tuned for.

Environments: the built-in scenarios plus the held-out generated test set
(:mod:`bench.environments`: offices, cluttered halls, irregular buildings,
seeds fixed before any tuning and never looked at while tuning). Each
(environment, noise, method, seed) is one run of the simulator's loop
(:func:`run_loop`, the same steps as ``swarm sim``) from the environment's
starts, with the run seed driving the controller's and the sensor's draws;
J_true is the noiseless J of the robots' true positions. Step n is the n-th
iteration of the loop (n = 1..K): its J is measured after n - 1 moves.

The oracle (:mod:`bench.oracle`) knows the map. It runs after the on-line
methods and also polishes the best final configuration any of them reached
(noiseless or noisy), so no on-line method beats it: J / oracle <= 1 at the
final step. It polishes the best configuration any earlier run of the
benchmark found too (``bench/oracle_best.json``, seed 1; the on-line best is
seed 0), and a better one found now is written back, so the oracle's J of an
environment never goes down from one run to the next and J / oracle stays
comparable across runs (it moved by up to 1.3% when each run searched alone).
Results go to JSON; the markdown and the figures are made from the JSON only.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import platform
import re
import statistics
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.environments import FAMILIES, environments, generate
from bench.oracle import oracle
from swarm.app.sim import SimResult, simulate, true_coverage
from swarm.domain.clock import Clock
from swarm.domain.scenario import Scenario, SensorSettings, builtin_names, load_scenario

__all__ = [
    "METHODS",
    "NOISE",
    "GOALS",
    "environment",
    "family_of",
    "default_environments",
    "run_loop",
    "make_scenario",
    "steps_to_fraction",
    "spread",
    "checkpoints",
    "run",
    "markdown",
    "plot",
]

METHODS = ("explore", "cao", "hybrid", "spsa")
NOISE = {"noiseless": SensorSettings(0.0, 0.0), "noisy": SensorSettings(0.05, 0.05)}  # pose, range std, metres
SEEDS = (1, 2)  # two run seeds per environment: 29 environments x 2 noises x 4 methods x 2 = 464 runs of 500 steps, about 40 min on 2 cores
ITERATIONS = 500
ORACLE: dict[str, Any] = {"restarts": 6, "points": 700}
#: ``run`` keywords for ``--quick``.
QUICK: dict[str, Any] = {
    "scenarios": ("convex", "office0"),
    "seeds": (1, 2),
    "iterations": 150,
    "methods": ("explore", "cao"),
    "oracle_settings": {"restarts": 1, "points": 200},
}
CURVE_STRIDE = 5  # steps between stored curve points
#: The issue's goals for the new controller, checked in the report: (step, noise, least median J / oracle).
GOALS = {"noiseless": (300, 0.98), "noisy": (300, 0.95)}
_GENERATED = re.compile(r"^(?P<family>[a-z]+)(?P<seed>\d+)$")


def family_of(name: str) -> str:
    """``"built-in"`` or the generated family of an environment name (``office103`` -> ``office``)."""
    if name in builtin_names():
        return "built-in"
    m = _GENERATED.match(name)
    if m is None or m["family"] not in FAMILIES:
        raise ValueError(f"unknown environment {name!r}: a built-in ({', '.join(builtin_names())}) or FAMILY+SEED with FAMILY in {', '.join(FAMILIES)}")
    return m["family"]


def environment(name: str) -> Scenario:
    """A built-in scenario, or the generated one named FAMILY+SEED (e.g. ``hall104``)."""
    fam = family_of(name)
    if fam == "built-in":
        return load_scenario(name)
    m = _GENERATED.match(name)
    assert m is not None  # family_of checked it
    return generate(fam, int(m["seed"]))


def default_environments() -> list[str]:
    """The built-ins and the held-out generated test set."""
    return [*builtin_names(), *(f"{f}{s}" for f, s in environments("test"))]


def make_scenario(name: str, *, noise: str, seed: int, iterations: int) -> Scenario:
    """Environment ``name`` with the given noise setting, run seed and iterations."""
    sc = dataclasses.replace(environment(name), sensor=NOISE[noise])
    return sc.replace(seed=seed, iterations=iterations)


def run_loop(scenario: Scenario, method: str, *, clock: Clock | None = None) -> SimResult:
    """:func:`swarm.app.sim.simulate` with the optimizer ``method`` (any installed algorithm)."""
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
    """Steps at which J is reported: K/5, 2K/5, 3K/5 and K (100, 200, 300, 500 for K = 500)."""
    return sorted({max(1, iterations // 5), max(1, 2 * iterations // 5), max(1, 3 * iterations // 5), iterations})


#: The best configuration the oracle has found so far per environment: {name: {"J", "positions"}}.
KNOWN_BEST = Path(__file__).with_name("oracle_best.json")


def load_known_best(path: Path) -> dict[str, Any]:
    """The known-best file's entries, or none if it does not exist; a damaged file is an error naming it."""
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable JSON file of known-best oracle configurations: {exc}") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) and "positions" in v and "J" in v for v in data.values()):
        raise ValueError(f"{path}: every entry must be an object with 'J' and 'positions'")
    return data


# --- the tasks (run in worker processes) ----------------------------------------------


def _oracle_task(name: str, settings: dict[str, Any], seeds: list[list[list[float]]]) -> dict[str, Any]:
    cpu = time.process_time()
    sc = environment(name)
    world = sc.world()
    res = oracle(world, sc.ranges, sc.radius, seeds=[np.array(s) for s in seeds], **settings)
    return {
        "J": res.J,
        "positions": res.positions.tolist(),
        "upper_bound": res.upper_bound,
        "start_J": true_coverage(world, sc.starts, sc.ranges),
        "free_area": world.area,
        "robots": len(sc.robots),
        "restarts": res.restarts,
        "evaluations": res.evaluations,
        "source": res.source,
        "seed_J": list(res.seed_J),
        "wall_s": res.wall_s,
        "cpu_s": time.process_time() - cpu,
    }


def _run_task(name: str, noise: str, method: str, seed: int, iterations: int) -> dict[str, Any]:
    cpu = time.process_time()
    res = run_loop(make_scenario(name, noise=noise, seed=seed, iterations=iterations), method)
    return {
        "J_true": res.J_true,
        "final_positions": res.positions[-1],
        "distance": float(sum(res.distance)),
        "wall_s": res.wall_s,
        "cpu_s": time.process_time() - cpu,
    }


def _task(job: tuple[Any, ...]) -> tuple[tuple[Any, ...], dict[str, Any]]:
    kind, *args = job
    return job, (_oracle_task(*args) if kind == "oracle" else _run_task(*args))


# --- the benchmark ---------------------------------------------------------------------


def _machine() -> dict[str, Any]:
    return {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(), "processor": platform.machine()}


def _execute(jobs: list[tuple[Any, ...]], workers: int, record: Any) -> None:
    if workers <= 1:
        for job in jobs:
            record(*_task(job))
        return
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        for job, res in pool.imap_unordered(_task, jobs):
            record(job, res)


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
    known_best: str | Path | None = None,
) -> dict[str, Any]:
    """Run every (environment, noise, method, seed), then the oracle; write quality.json, quality.md and figures.

    known_best: a file of the best oracle configurations found before (:data:`KNOWN_BEST`),
    polished as well and updated with any better one found; None: neither read nor written.
    """
    t0 = time.perf_counter()
    known = load_known_best(Path(known_best)) if known_best is not None else {}
    scenarios = list(scenarios or default_environments())
    for s in scenarios:
        family_of(s)  # an unknown name fails before any work
    oracle_settings = dict(ORACLE if oracle_settings is None else oracle_settings)
    done: dict[tuple[Any, ...], dict[str, Any]] = {}
    total = len(scenarios) * (1 + len(noises) * len(methods) * len(seeds))

    def record(job: tuple[Any, ...], res: dict[str, Any]) -> None:
        key = job[:2] if job[0] == "oracle" else job
        done[key] = res
        what = f"oracle {job[1]}: J {res['J']:.4f} ({res['source']})" if job[0] == "oracle" else f"{job[1]} {job[2]} {job[3]} seed {job[4]}: J_true {res['J_true'][-1]:.4f}"
        print(f"[{len(done)}/{total} {time.perf_counter() - t0:6.0f} s] {what} ({res['wall_s']:.1f} s, CPU {res['cpu_s']:.1f} s)", file=sys.stderr, flush=True)

    # Noisy runs cost more (J_true is computed apart): start them first.
    runs = [("run", s, n, m, seed, iterations) for n in reversed(list(noises)) for s in scenarios for m in methods for seed in seeds]
    _execute(runs, workers, record)
    # The oracle also polishes the best final configuration of any on-line run, so none beats it.
    oracle_jobs: list[tuple[Any, ...]] = []
    for s in scenarios:
        finals = [done[("run", s, n, m, seed, iterations)] for n in noises for m in methods for seed in seeds]
        best = max(finals, key=lambda r: r["J_true"][-1])
        seeds_of = [best["final_positions"]] + ([known[s]["positions"]] if s in known else [])
        oracle_jobs.append(("oracle", s, oracle_settings, seeds_of))
    _execute(oracle_jobs, workers, record)
    if known_best is not None:
        better = {s: {"J": done[("oracle", s)]["J"], "positions": done[("oracle", s)]["positions"]} for s in scenarios if done[("oracle", s)]["J"] > known.get(s, {}).get("J", -1.0)}
        if better:
            Path(known_best).write_text(json.dumps({**known, **better}, indent=1) + "\n")
            print(f"{known_best}: better oracle configurations for {', '.join(sorted(better))}", file=sys.stderr)

    marks = checkpoints(iterations)
    curve_steps = sorted({*range(CURVE_STRIDE, iterations + 1, CURVE_STRIDE), 1, iterations})
    results: dict[str, Any] = {
        "command": command,
        "machine": _machine(),
        "workers": max(1, workers),
        "settings": {
            "scenarios": scenarios,
            "families": {s: family_of(s) for s in scenarios},
            "seeds": list(seeds),
            "iterations": iterations,
            "checkpoints": marks,
            "noise": {n: dataclasses.asdict(NOISE[n]) for n in noises},
            "methods": list(methods),
            "oracle": oracle_settings,
            "known_best": known_best is not None,
        },
        "oracle": {s: done[("oracle", s)] for s in scenarios},
        "rows": [],
        "curves": {n: {s: {} for s in scenarios} for n in noises},
    }
    for n in noises:
        for s in scenarios:
            J_oracle = done[("oracle", s)]["J"]
            for m in methods:
                per_run = [done[("run", s, n, m, seed, iterations)] for seed in seeds]
                curves = np.array([r["J_true"] for r in per_run])  # (seeds, K)
                per_seed: dict[str, list[float]] = {f"J_true@{c}": curves[:, c - 1].tolist() for c in marks}
                for c in marks:
                    per_seed[f"J/oracle@{c}"] = (curves[:, c - 1] / J_oracle).tolist()
                per_seed["steps_to_95%"] = [float(steps_to_fraction(c)) for c in curves]
                per_seed["distance_m"] = [r["distance"] for r in per_run]
                results["rows"].append(
                    {
                        "scenario": s,
                        "family": family_of(s),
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
    for n in noises:
        plot(results, out_dir / f"quality_curves_{n}.png", noise=n)
    print(f"wrote {out_dir / 'quality.json'}, quality.md and quality_curves_*.png in {results['wall_s']:.0f} s", file=sys.stderr)
    return results


# --- reports, from the JSON only --------------------------------------------------------


def _cell(s: dict[str, float], fmt: str = ".3f") -> str:
    return f"{s['median']:{fmt}} ({s['min']:{fmt}}–{s['max']:{fmt}})"


def _groups(results: dict[str, Any]) -> list[tuple[str, list[str]]]:
    """(label, environments) per family present, then overall."""
    st = results["settings"]
    fams = st.get("families") or {s: family_of(s) for s in st["scenarios"]}
    order = ["built-in", *FAMILIES]
    groups = [(f, [s for s in st["scenarios"] if fams[s] == f]) for f in order]
    groups = [(f, envs) for f, envs in groups if envs]
    return [*groups, ("overall", list(st["scenarios"]))] if len(groups) > 1 else groups


def _group_stats(rows: dict[tuple[str, str, str], Any], envs: list[str], noise: str, method: str, key: str) -> tuple[float, float]:
    """Median over environments of the per-environment median over seeds, and the worst single run."""
    meds = [rows[(s, noise, method)]["summary"][key]["median"] for s in envs]
    worst = min(rows[(s, noise, method)]["summary"][key]["min"] for s in envs)
    return statistics.median(meds), worst


def markdown(results: dict[str, Any]) -> str:
    """The report as markdown tables, from a :func:`run` result (or its JSON)."""
    m, st = results["machine"], results["settings"]
    marks = st["checkpoints"]
    K = st["iterations"]
    methods = st["methods"]
    noise = "; ".join(f"{n} pose {v['pose_noise']} m, range {v['range_noise']} m" for n, v in st["noise"].items())
    rows = {(r["scenario"], r["noise"], r["method"]): r for r in results["rows"]}
    lines = [
        f"Generated by `{results['command']}` on {m['platform']} ({m['cpus']} CPUs, {m['processor']}, Python {m['python']}) "
        f"in {results['wall_s']:.0f} s wall ({results['cpu_s']:.0f} s of CPU in the runs and the oracle, "
        f"{results['workers']} worker processes); written by bench/quality.py from quality.json, do not edit.",
        "",
        f"{len(st['scenarios'])} environments; run seeds {', '.join(map(str, st['seeds']))} from each environment's starts, {K} steps. "
        f"Noise: {noise}. "
        "J_true is the noiseless J of the true positions; step n is the n-th iteration (after n - 1 moves). "
        "J / oracle divides J_true by the oracle's J; the oracle also polished the best final configuration of any run, "
        "so the final J / oracle is at most 1. Steps to 95% is the first step reaching 95% of the run's own final J_true.",
    ]
    groups = _groups(results)
    for n in st["noise"]:
        for c in sorted({marks[-1], *(g[0] for g in GOALS.values() if g[0] in marks)}):
            lines += [
                "",
                f"J / oracle at step {c}, {n}: median over environments of the median over seeds / worst single run:",
                "",
                "| family | environments | " + " | ".join(methods) + " |",
                "|---|---:|" + "---:|" * len(methods),
            ]
            for label, envs in groups:
                cells = ["{:.3f} / {:.3f}".format(*_group_stats(rows, envs, n, mt, f"J/oracle@{c}")) for mt in methods]
                lines.append(f"| {label} | {len(envs)} | " + " | ".join(cells) + " |")
    if "explore" in methods:
        lines += ["", "Goals for `explore` (median over seeds, per environment):", ""]
        lines += ["| goal | met in | not met in |", "|---|---:|---|"]
        for n, (step, least) in GOALS.items():
            if n not in st["noise"] or step not in marks:
                continue
            miss = [s for s in st["scenarios"] if rows[(s, n, "explore")]["summary"][f"J/oracle@{step}"]["median"] < least]
            lines.append(f"| J / oracle >= {least} at step {step}, {n} | {len(st['scenarios']) - len(miss)} of {len(st['scenarios'])} | {', '.join(miss) or '–'} |")
        for n in st["noise"]:
            slow = [s for s in st["scenarios"] if rows[(s, n, "explore")]["summary"]["steps_to_95%"]["median"] > 200]
            lines.append(f"| 95% of the final J by step 200, {n} | {len(st['scenarios']) - len(slow)} of {len(st['scenarios'])} | {', '.join(slow) or '–'} |")
            if "cao" in methods:
                worse = [
                    s
                    for s in st["scenarios"]
                    if rows[(s, n, "explore")]["summary"][f"J_true@{K}"]["median"] < rows[(s, n, "cao")]["summary"][f"J_true@{K}"]["median"]
                ]
                lines.append(f"| never worse than CAO at step {K}, {n} | {len(st['scenarios']) - len(worse)} of {len(st['scenarios'])} | {', '.join(worse) or '–'} |")
    lines += [
        "",
        f"Oracle (offline, knows the map; restarts {st['oracle'].get('restarts')}, lattice {st['oracle'].get('points')} points, "
        + ("plus the best on-line final configuration (seed 0) and the best any earlier run found (seed 1), polished):" if st.get("known_best") else "plus the best on-line final configuration, polished):"),
        "",
        "| environment | robots | start J | oracle J | from | upper bound | oracle / bound | oracle s |",
        "|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    for s, o in results["oracle"].items():
        lines.append(
            f"| {s} | {o.get('robots', '')} | {o['start_J']:.3f} | {o['J']:.4f} | {o.get('source', '')} | {o['upper_bound']:.4f} "
            f"| {o['J'] / o['upper_bound']:.3f} | {o['wall_s']:.1f} |"
        )
    for n in st["noise"]:
        head = " | ".join(f"J_true@{c}" for c in marks)
        lines += [
            "",
            f"All figures, {n} (median over seeds, min–max):",
            "",
            f"| environment | method | {head} | J / oracle@{K} | steps to 95% | distance m |",
            "|---|---|" + "---:|" * (len(marks) + 3),
        ]
        for s in st["scenarios"]:
            for mt in methods:
                sm = rows[(s, n, mt)]["summary"]
                cells = [_cell(sm[f"J_true@{c}"]) for c in marks]
                cells += [_cell(sm[f"J/oracle@{K}"]), _cell(sm["steps_to_95%"], ".0f"), _cell(sm["distance_m"], ".1f")]
                lines.append(f"| {s} | {mt} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(results: dict[str, Any], path: str | Path, *, noise: str = "noiseless") -> None:
    """J_true / oracle against step, per family: median over the family's environments of each method's median."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    groups = _groups(results)
    cols = min(3, len(groups))
    nrows = -(-len(groups) // cols)
    fig = Figure(figsize=(4.4 * cols, 3.4 * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    colours = {"explore": "tab:green", "cao": "tab:blue", "hybrid": "tab:purple", "spsa": "tab:orange", "baseline": "tab:gray"}
    for ax, (label, envs) in zip(axes, groups):
        for mt in results["settings"]["methods"]:
            steps = results["curves"][noise][envs[0]][mt]["steps"]
            ratio = np.array([np.array(results["curves"][noise][s][mt]["median"]) / results["oracle"][s]["J"] for s in envs])
            (line,) = ax.plot(steps, np.median(ratio, axis=0), label=mt, lw=1.5, color=colours.get(mt))
            if len(envs) > 1:
                ax.fill_between(steps, ratio.min(axis=0), ratio.max(axis=0), color=line.get_color(), alpha=0.15, lw=0)
        ax.axhline(1.0, color="k", ls="--", lw=1, label="oracle")
        ax.set_title(f"{label} ({len(envs)} environment{'s' if len(envs) > 1 else ''})")
        ax.set_xlabel("step")
        ax.set_ylabel("J_true / oracle")
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
    for ax in axes[len(groups) :]:
        ax.axis("off")
    axes[0].legend(loc="lower right", fontsize=7)
    st = results["settings"]
    fig.suptitle(
        f"Coverage against the oracle, {noise}: median over environments of the median over seeds {', '.join(map(str, st['seeds']))} "
        "(band: best and worst environment)",
        fontsize=9,
    )
    fig.savefig(path, dpi=110)
