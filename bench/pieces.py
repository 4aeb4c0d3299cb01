"""Cost of the pieces of one step, in this process, as the map and the team grow.

* sensing: ``swarm.domain.geometry.visibility_polygon`` per robot vs the number of
  obstacle edges, at the scaling scenarios' range (6 m) and with every edge in
  range (the sweep casts one ray per critical direction against every edge in
  range, so it grows about quadratically in those edges);
* the coordinator, vs the team size M: J (``swarm.domain.geometry.coverage``, the
  shapely union), the feasibility oracle (built from the M polygons, then N
  candidates judged: each robot inside its polygon shrunk by the body radius,
  and the separation) and one CAO step (observe + propose: N candidates, the windowed
  least-squares fit of eq. (6), the surrogate's argmax);
* one CAO step vs the number of regressor terms L (window L + T_h, so the fit
  is O(L^3)).

Every figure is the best of a few repeated calls on the same inputs, in ms: the
least disturbed by other work on a shared machine.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from bench.pingpong import percentile
from bench.scenarios import scattered
from coordinator.cao import CAO, fit_theta
from swarm.domain.feasibility import Feasibility
from swarm.domain.geometry import World, coverage, visibility_polygon
from swarm.domain.scenario import Mission, parse_scenario

__all__ = ["time_call", "boxes_world", "free_positions", "visibility_vs_edges", "coordinator_vs_team", "cao_vs_terms", "run"]


def time_call(fn: Callable[[], Any], *, repeat: int = 5, warmup: int = 1) -> float:
    """Best wall time of ``fn()`` over ``repeat`` calls, milliseconds."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - t0)
    return min(samples) / 1e6


def boxes_world(n_boxes: int, *, size: float = 30.0, seed: int = 0) -> World:
    """A size x size square with ``n_boxes`` disjoint boxes on a jittered grid: 4 + 4 * n_boxes edges."""
    rng = np.random.default_rng(seed)
    boundary = np.array([[0.0, 0.0], [size, 0.0], [size, size], [0.0, size]])
    if n_boxes == 0:
        return World(boundary)
    side = math.ceil(math.sqrt(n_boxes))
    cell = (size - 2.0) / side
    w = 0.45 * cell  # leaves free corridors between the cells
    cells = rng.permutation(side * side)[:n_boxes]
    obstacles = []
    for c in cells:
        x0 = 1.0 + (c % side) * cell + rng.uniform(0.05, 0.5) * (cell - w)
        y0 = 1.0 + (c // side) * cell + rng.uniform(0.05, 0.5) * (cell - w)
        obstacles.append(np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + w], [x0, y0 + w]]))
    return World(boundary, tuple(obstacles))


def free_positions(world: World, n: int, *, seed: int = 0, clearance: float = 0.2) -> np.ndarray:
    """(n, 2) random points of the free space at least ``clearance`` m from any edge, metres."""
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = world.free.bounds
    out: list[np.ndarray] = []
    while len(out) < n:
        p = rng.uniform([xmin, ymin], [xmax, ymax])
        if world.contains(p[None])[0] and world.clearance((float(p[0]), float(p[1]))) >= clearance:
            out.append(p)
    return np.array(out)


def visibility_vs_edges(
    boxes: Sequence[int] = (0, 12, 49, 199), *, ranges: Sequence[float] = (6.0, 60.0), positions: int = 20, repeat: int = 20
) -> list[dict[str, Any]]:
    """Visibility polygon time per robot vs obstacle edges (4 + 4 * boxes) and range."""
    rows = []
    for n in boxes:
        world = boxes_world(n)
        pts = free_positions(world, positions, seed=n)
        for r in ranges:
            times = [time_call(partial(visibility_polygon, world, p, r), repeat=repeat) for p in pts]
            in_range = [_edges_in_range(world, p, r) for p in pts]
            rows.append(
                {
                    "edges": int(len(world.edges)),
                    "range_m": r,
                    "edges_in_range_mean": float(np.mean(in_range)),
                    "median_ms": percentile(times, 50),
                    "p90_ms": percentile(times, 90),
                }
            )
    return rows


def _edges_in_range(world: World, p: np.ndarray, r: float) -> int:
    a = world.edges[:, 0] - p
    s = world.edges[:, 1] - world.edges[:, 0]
    ss = np.einsum("ij,ij->i", s, s)
    u = np.clip(-np.einsum("ij,ij->i", a, s) / np.where(ss > 0, ss, 1.0), 0.0, 1.0)
    near = a + u[:, None] * s
    return int(np.count_nonzero(np.einsum("ij,ij->i", near, near) < r * r))


def _primed_cao(mission: Mission, x: np.ndarray, *, seed: int = 0) -> tuple[CAO, int]:
    """A CAO whose window (L + T_h measurements) is full, around configuration x; and the next step."""
    rng = np.random.default_rng(seed)
    cao = CAO(mission)
    w = mission.optimizer.L + mission.optimizer.T_h
    for k in range(w):
        cao.observe(k, x + 0.1 * rng.standard_normal(x.shape), float(rng.uniform(0.3, 0.6)))
    return cao, w


def coordinator_vs_team(teams: Sequence[int] = (5, 16, 32, 64), *, repeat: int = 9) -> list[dict[str, Any]]:
    """Per-step coordinator pieces vs M on the scattered 60 m x 60 m scenario, robots spread at random."""
    rows = []
    for m in teams:
        sc = parse_scenario(scattered(m), source=f"scattered({m})")
        world, mission = sc.world(), sc.mission()
        x = free_positions(world, m, seed=m, clearance=0.5)
        polys = [visibility_polygon(world, p, r) for p, r in zip(x, sc.ranges)]
        # The same team packed at its start (a 1.2 m grid in a corner): every polygon meets
        # every other, and dozens of robots see the same walls.
        packed = [visibility_polygon(world, p, r) for p, r in zip(sc.starts, sc.ranges)]
        feas = Feasibility.for_mission(polys, mission)
        cao, k = _primed_cao(mission, x)
        rng = np.random.default_rng(m)
        candidates = x[None] + 0.2 * rng.standard_normal((mission.optimizer.N, m, 2))

        def cao_step() -> None:
            cao.observe(k, x, 0.5)
            cao.propose(k, x, feas)
            del cao.xs[-1], cao.Js[-1]  # keep the window as it was

        rows.append(
            {
                "robots": m,
                "union_ms": time_call(lambda: coverage(polys, mission.free_area, x), repeat=repeat),
                "union_shapely_ms": time_call(lambda: shapely.union_all([Polygon(p) for p in polys]).area / mission.free_area, repeat=repeat),
                "union_packed_ms": time_call(lambda: coverage(packed, mission.free_area, sc.starts), repeat=repeat),
                "union_packed_shapely_ms": time_call(lambda: shapely.union_all([Polygon(p) for p in packed]).area / mission.free_area, repeat=repeat),
                "feasibility_ms": time_call(lambda: Feasibility.for_mission(polys, mission)(candidates), repeat=repeat),
                "cao_step_ms": time_call(cao_step, repeat=repeat),
                "polygon_vertices_mean": float(np.mean([len(p) for p in polys])),
            }
        )
    return rows


def cao_vs_terms(terms: Sequence[int] = (11, 21, 41, 81), *, robots: int = 16, repeat: int = 9) -> list[dict[str, Any]]:
    """One CAO step (and the least-squares fit alone) vs L, for a team of ``robots``."""
    sc = parse_scenario(scattered(robots), source=f"scattered({robots})")
    world = sc.world()
    x = free_positions(world, robots, seed=robots, clearance=0.5)
    polys = [visibility_polygon(world, p, r) for p, r in zip(x, sc.ranges)]
    rows = []
    for L in terms:
        mission = dataclasses.replace(sc.mission(), optimizer=dataclasses.replace(sc.optimizer, L=L))
        feas = Feasibility.for_mission(polys, mission)
        cao, k = _primed_cao(mission, x)
        w = L + mission.optimizer.T_h
        phi = cao.phi(np.array(cao.xs[-w:]))
        J = np.array(cao.Js[-w:])

        def step() -> None:
            cao.observe(k, x, 0.5)
            cao.propose(k, x, feas)
            del cao.xs[-1], cao.Js[-1]

        rows.append(
            {
                "L": L,
                "robots": robots,
                "window": w,
                "cao_step_ms": time_call(step, repeat=repeat),
                "fit_ms": time_call(lambda: fit_theta(phi, J), repeat=repeat),
            }
        )
    return rows


def main(*, out: str, command: str) -> dict[str, Any]:
    """``python -m bench pieces``: every table, written to ``out/pieces.json`` and ``out/pieces.md``."""
    from bench.runtime_report import pieces_lines

    results = run()
    results["command"] = command
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "pieces.json").write_text(json.dumps(results, indent=1))
    machine = f"{platform.platform()} ({os.cpu_count()} CPUs, Python {platform.python_version()})"
    head = f"Generated by `{command}` on {machine} in {results['wall_s']:.0f} s; written by bench/pieces.py, do not edit."
    (out_dir / "pieces.md").write_text("\n".join([head, "", *pieces_lines(results)]) + "\n")
    print(f"wrote {out_dir / 'pieces.json'} and {out_dir / 'pieces.md'}", file=sys.stderr)
    return results


def run(*, quick: bool = False) -> dict[str, Any]:
    """Every table of this module (``quick``: tiny sizes, for tests)."""
    if quick:
        return {
            "visibility": visibility_vs_edges((0, 2), ranges=(6.0,), positions=2, repeat=1),
            "coordinator": coordinator_vs_team((2, 3), repeat=1),
            "cao_terms": cao_vs_terms((5, 7), robots=2, repeat=1),
        }
    t0 = time.perf_counter()
    out: dict[str, Any] = {"visibility": visibility_vs_edges(), "coordinator": coordinator_vs_team(), "cao_terms": cao_vs_terms()}
    out["wall_s"] = time.perf_counter() - t0
    return out
