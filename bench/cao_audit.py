"""Audit of CAO's implementation details: does the faithful CAO lose coverage to one of them?

Each variant changes exactly one detail of :class:`coordinator.cao.CAO` or of the
feasibility rule it is given, and runs the simulator's loop (the same steps as
:func:`swarm.app.sim.simulate`: robots from :func:`swarm.app.sim.make_robot`,
J from the reported polygons, ``observe``, ``propose``, ``Feasibility.limit``),
noiseless, on the built-ins obstacles3/obstacles5/heterogeneous and the *tuning*
generated environments only (never the held-out test seeds >= 100).

Variants:

- ``cao``: as implemented (checked bit for bit against ``simulate``);
- ``map``: feasibility from the true map: each robot's candidate in World.free shrunk
  by the radius, the straight segment from its current position inside it too, plus
  the separation; still the 0.25 m motion limit (not available to the method: the
  coordinator knows no map);
- ``nostd``: plain ``lstsq`` on phi, no feature standardisation;
- ``raw``: u = x in metres in the regressor (no 1 + (x - lo) / span);
- ``Th0`` / ``Th40``: window L + T_h with T_h = 0 / 40 (default 10);
- ``shrink0``: current visibility polygon shrunk by 0 instead of the radius;
- ``union``: union of every polygon any robot reported so far, shrunk by the
  radius, with the straight segment from the current position inside it too
  (on a 5 cm raster, eroded by the radius plus one cell: see :class:`SeenGrid`).

``python -m bench.cao_audit`` writes bench/results/cao_audit.md (and .json).
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from bench.quality import _GENERATED, family_of, make_scenario
from coordinator.cao import CAO, Regressor
from swarm.app.sim import make_robot, simulate
from swarm.domain.feasibility import Feasibility
from swarm.domain.geometry import World, as_polygon, coverage
from swarm.domain.scenario import Mission, Scenario
from transport.messages import Targets

ENVIRONMENTS = (
    "obstacles3", "obstacles5", "heterogeneous",
    "office0", "office1", "office2", "office3", "office4",
    "hall0", "hall1", "building0", "building1",
)  # fmt: skip
SEEDS = (1, 2, 3)
ITERATIONS = 300
VARIANTS = ("cao", "map", "nostd", "raw", "Th0", "Th40", "shrink0", "union")
#: The report's sections: every variant on the brief's 3 seeds, then the cheap variants
#: (all but ``union``, ~10x slower) on 3 more seeds, to tell effects from seed noise.
SECTIONS = (
    ("Seeds 1-3, every variant", VARIANTS, SEEDS),
    ("Seeds 4-6, every variant but union (a check of the above)", tuple(v for v in VARIANTS if v != "union"), (4, 5, 6)),
)


# --- the variants ----------------------------------------------------------------------


class RawRegressor(Regressor):
    """phi on u = x (metres), without the 1 + (x - lo) / span mapping."""

    def __call__(self, x: np.ndarray) -> np.ndarray:
        quad = x[:, self.pairs[:, 0]] * x[:, self.pairs[:, 1]]
        cubic = x[:, self.triples[:, 0]] * x[:, self.triples[:, 1]] * x[:, self.triples[:, 2]]
        return np.concatenate([np.ones((len(x), 1)), quad, cubic], axis=1)


class AuditCAO(CAO):
    """CAO with the fit and the regressor switchable; counts feasible candidates."""

    def __init__(self, mission: Mission, *, standardise: bool = True, raw: bool = False) -> None:
        super().__init__(mission)
        self.standardise = standardise
        if raw:
            self.phi = RawRegressor(mission)
        self.candidates_drawn = 0
        self.candidates_feasible = 0
        self.holds = 0  # steps with no feasible candidate

    def propose(self, step: int, positions: np.ndarray, feasible: Feasibility) -> np.ndarray:
        counted = _Counting(feasible, self)
        if self.standardise:
            return super().propose(step, positions, counted)  # type: ignore[arg-type]
        x = np.asarray(positions, dtype=float)
        cand = self.candidates(step, x)
        ok = counted(cand)
        if not ok.any():
            return x.copy()
        cand = cand[ok]
        if len(self.Js) < 2:
            return cand[0]
        w = self.settings.L + self.settings.T_h
        X = np.array(self.xs[-w:])
        J = np.array(self.Js[-w:])
        theta, *_ = np.linalg.lstsq(self.phi(X), J, rcond=None)  # plain eq. (6), no scaling
        J_hat = self.phi(cand.reshape(len(cand), -1)) @ theta
        return cand[int(np.argmax(J_hat))]


class _Counting:
    def __init__(self, feasible: Feasibility, owner: AuditCAO) -> None:
        self.feasible, self.owner = feasible, owner

    def __call__(self, candidates: np.ndarray) -> np.ndarray:
        ok = self.feasible(candidates)
        self.owner.candidates_drawn += len(ok)
        self.owner.candidates_feasible += int(ok.sum())
        self.owner.holds += int(not ok.any())
        return ok


class RegionFeasibility(Feasibility):
    """Feasibility with one shared safe region (already shrunk) and a straight-segment check.

    A robot's point is feasible if it and the straight segment from the robot's
    current position (``positions``, (M, 2) metres) to it lie in ``region``.
    """

    def __init__(self, polygons: Sequence[np.ndarray], mission: Mission, *, region: Any, positions: np.ndarray) -> None:
        super().__init__(polygons, mission.radius, separation=mission.separation, max_step=mission.max_step)
        self.region = region
        self.positions = np.asarray(positions, dtype=float)

    def robot_ok(self, i: int, points: np.ndarray) -> np.ndarray:
        if self.region.is_empty:
            return np.zeros(len(points), dtype=bool)
        start = np.broadcast_to(self.positions[i], points.shape)
        segs = shapely.linestrings(np.stack([start, points], axis=1))
        return np.asarray(shapely.covers(self.region, segs), dtype=bool)


class SeenGrid:
    """Everything any robot has reported so far, on a raster of ``cell`` metres.

    A union of hundreds of exact visibility polygons grows without bound in
    shapely (minutes and gigabytes on a hall), so the union is rasterised: a
    cell is seen if its centre was inside a reported polygon; the safe region
    is the seen cells whose every cell within ``margin + cell`` (one cell more
    than the radius, for the raster's own error) is seen too.
    """

    def __init__(self, bounds: tuple[float, float, float, float], *, margin: float, cell: float = 0.05) -> None:
        xmin, ymin, xmax, ymax = bounds
        self.cell = cell
        self.x0, self.y0 = xmin - cell, ymin - cell
        self.nx = math.ceil((xmax - xmin) / cell) + 3
        self.ny = math.ceil((ymax - ymin) / cell) + 3
        self.seen = np.zeros((self.ny, self.nx), dtype=bool)
        r = math.ceil((margin + cell) / cell)
        self.offsets = [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1) if math.hypot(dx, dy) * cell <= margin + cell]
        self.pad = r

    def add(self, polygon: np.ndarray) -> None:
        if len(polygon) < 3:
            return
        poly = as_polygon(polygon)
        x_lo, y_lo, x_hi, y_hi = poly.bounds
        i0, i1 = max(0, int((x_lo - self.x0) / self.cell)), min(self.nx, int((x_hi - self.x0) / self.cell) + 2)
        j0, j1 = max(0, int((y_lo - self.y0) / self.cell)), min(self.ny, int((y_hi - self.y0) / self.cell) + 2)
        cx = self.x0 + (np.arange(i0, i1) + 0.5) * self.cell
        cy = self.y0 + (np.arange(j0, j1) + 0.5) * self.cell
        gx, gy = np.meshgrid(cx, cy)
        self.seen[j0:j1, i0:i1] |= np.asarray(shapely.contains_xy(poly, gx, gy), dtype=bool)

    def safe(self) -> SeenGrid:
        """A grid whose ``seen`` is the safe (eroded) region of this one."""
        p = self.pad
        padded = np.pad(self.seen, p, constant_values=False)
        safe = self.seen.copy()
        for dy, dx in self.offsets:
            safe &= padded[p + dy : p + dy + self.ny, p + dx : p + dx + self.nx]
        out = object.__new__(SeenGrid)
        out.__dict__.update(self.__dict__)
        out.seen = safe
        return out

    def covers(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: which of ``points`` ((n, 2) metres) fall in a seen cell."""
        i = np.floor((points[:, 0] - self.x0) / self.cell).astype(int)
        j = np.floor((points[:, 1] - self.y0) / self.cell).astype(int)
        inside = (i >= 0) & (i < self.nx) & (j >= 0) & (j < self.ny)
        ok = np.zeros(len(points), dtype=bool)
        ok[inside] = self.seen[j[inside], i[inside]]
        return ok


class GridFeasibility(Feasibility):
    """Feasibility from a safe raster: the point and the straight segment to it (sampled every half cell) in safe cells."""

    def __init__(self, polygons: Sequence[np.ndarray], mission: Mission, *, grid: SeenGrid, positions: np.ndarray) -> None:
        super().__init__(polygons, mission.radius, separation=mission.separation, max_step=mission.max_step)
        self.grid = grid
        self.positions = np.asarray(positions, dtype=float)

    def robot_ok(self, i: int, points: np.ndarray) -> np.ndarray:
        d = points - self.positions[i]
        n = math.ceil(float(np.max(np.hypot(d[:, 0], d[:, 1]), initial=0.0)) / (0.5 * self.grid.cell)) + 1
        t = np.linspace(0.0, 1.0, n + 1)
        samples = self.positions[i][None, None, :] + t[None, :, None] * d[:, None, :]  # (n_points, n + 1, 2)
        return np.asarray(self.grid.covers(samples.reshape(-1, 2)).reshape(len(points), n + 1).all(axis=1), dtype=bool)


FeasibilityRule = Callable[[int, np.ndarray, list[np.ndarray]], Feasibility]


def _rule(variant: str, mission: Mission, world: World) -> FeasibilityRule:
    if variant == "map":
        region = world.free.buffer(-mission.radius, quad_segs=4)
        shapely.prepare(region)
        return lambda k, x, polys: RegionFeasibility(polys, mission, region=region, positions=x)
    if variant == "shrink0":
        return lambda k, x, polys: Feasibility(polys, 0.0, separation=mission.separation, max_step=mission.max_step)
    if variant == "union":
        seen = SeenGrid(mission.bounds, margin=mission.radius)

        def union(k: int, x: np.ndarray, polys: list[np.ndarray]) -> Feasibility:
            for p in polys:
                seen.add(p)
            return GridFeasibility(polys, mission, grid=seen.safe(), positions=x)

        return union
    return lambda k, x, polys: Feasibility.for_mission(polys, mission)


def _optimizer(variant: str, mission: Mission) -> AuditCAO:
    if variant == "nostd":
        return AuditCAO(mission, standardise=False)
    if variant == "raw":
        return AuditCAO(mission, raw=True)
    if variant in ("Th0", "Th40"):
        T_h = int(variant[2:])
        return AuditCAO(dataclasses.replace(mission, optimizer=dataclasses.replace(mission.optimizer, T_h=T_h)))
    return AuditCAO(mission)


# --- the loop --------------------------------------------------------------------------


def run_variant(sc: Scenario, variant: str) -> dict[str, Any]:
    """One noiseless run of ``variant`` on ``sc``: the loop of swarm.app.sim.simulate, step for step."""
    t0 = time.perf_counter()
    world = sc.world()
    mission = sc.mission()
    robots = [make_robot(sc, i, world) for i in range(len(sc.robots))]
    opt = _optimizer(variant, mission)
    rule = _rule(variant, mission, world)
    ids = tuple(r.id for r in sc.robots)
    K = sc.optimizer.iterations
    J_true: list[float] = []
    clearance = np.inf
    for k in range(K):
        states = [rb.sense(k) for rb in robots]
        x = np.array([s.pose for s in states], dtype=float)
        polys = [s.polygon for s in states]
        J = coverage(polys, mission.free_area, x)
        J_true.append(J)  # noiseless: the measured J is the true J
        clearance = min(clearance, *(world.clearance(p) for p in x))
        feasible = rule(k, x, polys)
        opt.observe(k, x, J)
        x_next = feasible.limit(x, opt.propose(k, x, feasible))
        if k + 1 < K:
            t = Targets(step=k, robot_ids=ids, targets=x_next, J=J, final=False)
            for rb in robots:
                rb.act(t)
    return {
        "J_true": J_true,
        "feasible_fraction": opt.candidates_feasible / max(1, opt.candidates_drawn),
        "holds": opt.holds,
        "min_clearance": float(clearance),
        "distance": float(sum(rb.distance for rb in robots)),
        "wall_s": time.perf_counter() - t0,
    }


# --- the audit -------------------------------------------------------------------------


def _scenario(name: str, seed: int, iterations: int) -> Scenario:
    """The noiseless run scenario; refuses the held-out generated test seeds (>= 100)."""
    m = _GENERATED.match(name)
    if family_of(name) != "built-in" and m is not None and int(m["seed"]) >= 100:
        raise ValueError(f"{name}: a held-out test environment, not for tuning")
    return make_scenario(name, noise="noiseless", seed=seed, iterations=iterations)


def run_section(
    *,
    environments: Sequence[str] = ENVIRONMENTS,
    variants: Sequence[str] = VARIANTS,
    seeds: Sequence[int] = SEEDS,
    iterations: int = ITERATIONS,
) -> dict[str, Any]:
    """Every (environment, seed, variant) run; J_true kept at the report's steps only."""
    t0 = time.perf_counter()
    # The loop reproduces swarm.app.sim.simulate for the unmodified method, bit for bit.
    check_sc = _scenario(environments[0], seeds[0], 60)
    same = run_variant(check_sc, "cao")["J_true"] == simulate(check_sc).J_true
    if not same:
        raise RuntimeError("the audit loop does not reproduce swarm.app.sim.simulate")
    runs: dict[str, dict[str, dict[str, Any]]] = {e: {v: {} for v in variants} for e in environments}
    total = len(environments) * len(variants) * len(seeds)
    n = 0
    for e in environments:
        for seed in seeds:
            sc = _scenario(e, seed, iterations)
            for v in variants:
                r = run_variant(sc, v)
                runs[e][v][str(seed)] = r
                n += 1
                print(
                    f"[{n}/{total} {time.perf_counter() - t0:5.0f} s] {e} {v} seed {seed}: J {r['J_true'][-1]:.4f} "
                    f"feasible {r['feasible_fraction']:.2f} holds {r['holds']} ({r['wall_s']:.1f} s)",
                    file=sys.stderr,
                    flush=True,
                )
    results = {
        "settings": {"environments": list(environments), "variants": list(variants), "seeds": list(seeds), "iterations": iterations},
        "loop_matches_simulate": same,
        "runs": runs,
        "wall_s": time.perf_counter() - t0,
    }
    for ev in runs.values():
        for rv in ev.values():
            for r in rv.values():
                r["J_marks"] = {str(c): r["J_true"][c - 1] for c in _marks(iterations)}
                del r["J_true"]  # the curves are not reported; keep the JSON small
    return results


def run(*, sections: Sequence[tuple[str, Sequence[str], Sequence[int]]] = (), iterations: int = ITERATIONS, out: str | Path = "bench/results", json_path: str | Path | None = None) -> list[dict[str, Any]]:
    """Run each (title, variants, seeds) section on ENVIRONMENTS; write cao_audit.md (and the JSON if asked)."""
    done = []
    for title, variants, seeds in sections or SECTIONS:
        res = run_section(variants=variants, seeds=seeds, iterations=iterations)
        res["title"] = title
        done.append(res)
    write(done, out, json_path)
    return done


#: Read off the tables of the run of 15 Dec (608 s): update them if the numbers change.
CONCLUSIONS = """
## Conclusions

- **Map-based feasibility (b) makes no difference.** It was within 0.005 of `cao` in 68 of 72 paired runs (1 better in seeds 1-3,
  0 better and 3 worse in seeds 4-6). About 82% of candidates are feasible under either rule, because CAO's perturbations
  (alpha_k = 0.2/(k+1)^0.15, 0.2 m down to 0.085 m) are much smaller than the visibility polygons. Office medians are
  identical except office0 (+0.002 in seeds 1-3, -0.011 in seeds 4-6). The claim that map feasibility does better on
  office maps is not reproduced.
- **The window matters; the current T_h = 10 is the best of the three.** T_h = 0 costs -0.031 (seeds 1-3) and -0.012
  (seeds 4-6) in the median over environments, worse in 28 of 33 and 23 of 29 decided runs (sign test p < 0.001 and
  p = 0.002). T_h = 40 does not help: -0.007 and -0.011 (p = 0.38 and 0.07).
- **The regressor's scaling does not cost coverage.** With no standardisation: -0.006 / -0.001 (p = 0.16 / 0.70). With raw
  coordinates: -0.003 / +0.000, mean per run -0.013 / -0.011. Neither helps, so keep both.
- **The feasibility margin does not cost coverage.** Shrinking by 0 gives -0.009 / +0.001, which is noise, and lets robots
  touch walls (minimum clearance 0.000 m). The union of past polygons (5 cm raster, 3 seeds only) gives +0.001
  (19 better / 13 worse, p = 0.38), which is noise, at 3.3 times the wall time.
- **Recommendation: adopt none of them.** `cao` as implemented is at least as good as every variant. For scale, the
  seed-to-seed spread of `cao` alone is about 0.028 (std). Its low coverage (median final J 0.41) is not caused by these
  details.
"""


def write(sections: list[dict[str, Any]], out: str | Path = "bench/results", json_path: str | Path | None = None) -> None:
    """cao_audit.md from the sections' results (the same dicts the JSON holds)."""
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    if json_path:
        Path(json_path).write_text(json.dumps(sections, indent=1))
    wall = sum(r["wall_s"] for r in sections)
    text = f"Generated by `python -m bench.cao_audit` (bench/cao_audit.py) in {wall:.0f} s wall, 1 process; do not edit.\n"
    for r in sections:
        text += f"\n## {r.get('title', 'runs')}\n\n" + markdown(r)
    text += CONCLUSIONS
    (out_dir / "cao_audit.md").write_text(text)
    print(f"wrote {out_dir / 'cao_audit.md'} ({wall:.0f} s of runs)", file=sys.stderr)


def _marks(K: int) -> list[int]:
    return sorted({K // 3, 2 * K // 3, K})


def _J(r: dict[str, Any], c: int) -> float:
    return float(r["J_marks"][str(c)])


def _final(results: dict[str, Any], e: str, v: str) -> list[float]:
    K = results["settings"]["iterations"]
    return [_J(r, K) for r in results["runs"][e][v].values()]


def _sign_p(better: int, worse: int) -> float:
    """Two-sided sign test p-value for ``better`` vs ``worse`` paired runs."""
    n, k = better + worse, min(better, worse)
    if n == 0:
        return 1.0
    return min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n)


def markdown(results: dict[str, Any]) -> str:
    st = results["settings"]
    envs, variants, K = st["environments"], st["variants"], st["iterations"]
    lines = [
        (f"{results['wall_s']:.0f} s wall. Noiseless, {K} steps, run seeds {', '.join(map(str, st['seeds']))}, from each environment's starts; "
        "tuning environments only (no held-out seed >= 100). "
        f"Loop reproduces `swarm.app.sim.simulate` bit for bit for `cao`: {results['loop_matches_simulate']}."),
        "",
        f"Final J_true (step {K}), median over seeds:",
        "",
        "| environment | " + " | ".join(variants) + " |",
        "|---|" + "---:|" * len(variants),
    ]
    for e in envs:
        meds = {v: statistics.median(_final(results, e, v)) for v in variants}
        best = max(meds.values())
        cells = [f"**{meds[v]:.4f}**" if meds[v] == best else f"{meds[v]:.4f}" for v in variants]
        lines.append(f"| {e} | " + " | ".join(cells) + " |")
    # Paired (same environment, same seed) differences against cao.
    lines += [
        "",
        ("Against `cao`, paired by environment and seed (final J_true difference, variant - cao): "
        "median of the per-environment medians, mean over all runs, runs better / worse (|diff| > 0.005), "
        "environments whose median is better / worse:"),
        "",
        "| variant | median env diff | mean run diff | runs better / worse | sign test p | envs better / worse | feasible candidates | hold steps / run | min clearance m |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for v in variants:
        env_meds, diffs = [], []
        for e in envs:
            a = results["runs"][e]["cao"]
            b = results["runs"][e][v]
            d = [_J(b[s], K) - _J(a[s], K) for s in a]
            diffs += d
            env_meds.append(statistics.median(_final(results, e, v)) - statistics.median(_final(results, e, "cao")))
        rs = [r for e in envs for r in results["runs"][e][v].values()]
        lines.append(
            f"| {v} | {statistics.median(env_meds):+.4f} | {float(np.mean(diffs)):+.4f} | "
            f"{sum(d > 0.005 for d in diffs)} / {sum(d < -0.005 for d in diffs)} | {_sign_p(sum(d > 0.005 for d in diffs), sum(d < -0.005 for d in diffs)):.3f} | "
            f"{sum(d > 0.005 for d in env_meds)} / {sum(d < -0.005 for d in env_meds)} | "
            f"{float(np.mean([r['feasible_fraction'] for r in rs])):.2f} | {float(np.mean([r['holds'] for r in rs])):.1f} | "
            f"{min(r['min_clearance'] for r in rs):.3f} |"
        )
    spread = [statistics.pstdev(_final(results, e, "cao")) for e in envs]
    lines += [
        "",
        (f"Seed-to-seed spread of `cao` itself (std over seeds of the final J_true): median over environments {statistics.median(spread):.4f}, "
        f"largest {max(spread):.4f}. A one-detail change gives another trajectory, so differences of this size are run-to-run noise."),
    ]
    marks = _marks(K)
    lines += ["", "J_true at steps " + ", ".join(map(str, marks)) + " (median over seeds, then median over environments):", ""]
    lines += ["| variant | " + " | ".join(f"step {c}" for c in marks) + " |", "|---|" + "---:|" * len(marks)]
    for v in variants:
        Js = [statistics.median(statistics.median(_J(r, c) for r in results["runs"][e][v].values()) for e in envs) for c in marks]
        lines.append(f"| {v} | " + " | ".join(f"{x:.4f}" for x in Js) + " |")
    lines += ["", "Wall time per run, s (median over all runs of the variant):", ""]
    lines += ["| " + " | ".join(variants) + " |", "|" + "---:|" * len(variants)]
    lines.append("| " + " | ".join(f"{statistics.median(r['wall_s'] for e in envs for r in results['runs'][e][v].values()):.2f}" for v in variants) + " |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    import argparse

    p = argparse.ArgumentParser(prog="python -m bench.cao_audit", description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=ITERATIONS)
    p.add_argument("--out", default="bench/results/local", help="folder for cao_audit.md (default bench/results/local, untracked; bench/results refreshes the committed one)")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON here")
    p.add_argument("--from-json", nargs="+", metavar="PATH", help="only rewrite the markdown from earlier --json files (their sections in order)")
    a = p.parse_args(argv)
    if a.from_json:
        sections = [sec for path in a.from_json for sec in json.loads(Path(path).read_text())]
        write(sections, a.out)
        return
    run(iterations=a.iterations, out=a.out, json_path=a.json)


if __name__ == "__main__":
    main()
