"""How well explore's learned visibility model ranks placements: ``python -m bench model``.

The explore controller plans on a visibility model of its own: rays cast on the
grid it learned from the robots' polygons (``coordinator.explore``). A placement
the model undervalues is one the controller never chooses, however good it is.
This measures that on the tuning environments (never the test set): run explore
(noiseless, seed 1) to step ``--at``, take its targets and an offline oracle's
placement (seeded from those targets, so it is at least as good), and for both
report

* J_true: the coverage the placement really gives;
* J_hat: the model's coverage of it (known cells of the learned map, as the
  planner counts them), as a fraction of the free area;
* recall: the share of the cells truly visible from the placement (cell
  centres inside the robots' exact visibility polygons) that the model's rays
  reach;
* unseen: the share of those cells the team has not seen yet (the model gives
  them no value: exploration, not the model, hides them).

Where J_true says the oracle's placement is better by more than the planner's
switching margin (1%) and J_hat does not, the model hides the better
placement from the controller: that is a limit of the model, not of the search.
Writes model.json and model.md.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import platform
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from bench.environments import environments
from bench.oracle import oracle
from bench.quality import make_scenario
from coordinator.core import CoordinatorCore
from coordinator.explore import Explorer
from swarm.app.sim import make_robot, true_coverage
from swarm.domain.clock import SystemClock
from swarm.domain.geometry import visibility_polygon
from swarm.domain.scenario import builtin_names
from transport.messages import RobotState, Targets

__all__ = ["DEFAULT_ENVIRONMENTS", "measure", "run"]

DEFAULT_ENVIRONMENTS = [*builtin_names(), *(f"{f}{s}" for f, s in environments("tune"))]
SWITCH = 0.01  # the relative gain a plan needs to replace the targets (Explorer.switch_gain)


def _model_view(ex: Explorer, positions: np.ndarray) -> np.ndarray:
    """(ny*nx,) bool: the cells the learned model says ``positions`` see together (the planner's own views)."""
    return np.logical_or.reduce(ex._at(positions, ex.blocking())[1])


def _true_view(world: Any, ex: Explorer, positions: np.ndarray) -> np.ndarray:
    """(ny*nx,) bool: the cells whose centres the robots at ``positions`` truly see."""
    m = ex.map
    gx, gy = np.meshgrid(m.xc, m.yc)
    seen = np.zeros(m.nx * m.ny, dtype=bool)
    for p, r in zip(positions, ex.ranges):
        poly = shapely.Polygon(visibility_polygon(world, p, float(r)))
        seen |= np.asarray(shapely.contains_xy(poly, gx, gy), dtype=bool).reshape(-1)
    return seen


def measure(name: str, at: int = 300, *, wall_lines: bool = False) -> dict[str, Any]:
    """Run explore on ``name`` to step ``at`` and compare its targets with the oracle's placement.

    ``wall_lines`` switches on ``Explorer.wall_lines`` for the run and for the model's views.
    """
    sc = make_scenario(name, noise="noiseless", seed=1, iterations=500)
    world = sc.world()
    clock = SystemClock()
    robots = [make_robot(sc, i, world, clock=clock) for i in range(len(sc.robots))]
    coord = CoordinatorCore(sc.replace(algorithm="explore").mission())
    ex = coord.optimizer
    assert isinstance(ex, Explorer)
    ex.wall_lines = wall_lines
    for k in range(at):
        states = {rb.robot_id: RobotState.from_msgpack(rb.sense(k).to_msgpack()) for rb in robots}
        targets = Targets.from_msgpack(coord.step(k, states).to_msgpack())
        if not targets.final:
            for rb in robots:
                rb.act(targets)
    ours = np.array(ex.targets, dtype=float)
    best = oracle(world, sc.ranges, sc.radius, seeds=[ours], restarts=6, points=700)
    known = ex._known()
    cell = ex.map.h**2 / world.area
    out: dict[str, Any] = {"environment": name, "robots": len(sc.robots), "at": at, "wall_lines": ex.wall_lines, "seen": ex.map.seen_area / world.area}
    for label, x in (("ours", ours), ("oracle", np.asarray(best.positions, dtype=float))):
        model, truth = _model_view(ex, x), _true_view(world, ex, x)
        out[label] = {
            "positions": x.tolist(),
            "J_true": true_coverage(world, x, sc.ranges),
            "J_hat": float(known[model].sum()) * cell,
            "recall": float(np.count_nonzero(model & truth)) / max(1, int(np.count_nonzero(truth))),
            "unseen": float(np.count_nonzero(truth & ~ex.map.seen.reshape(-1))) / max(1, int(np.count_nonzero(truth))),
        }
    o, u = out["oracle"], out["ours"]
    out["hidden"] = bool(o["J_true"] > (1 + SWITCH) * u["J_true"] and o["J_hat"] <= (1 + SWITCH) * u["J_hat"])
    return out


def _table(rows: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| environment | robots | seen | ours J_true | oracle J_true | ours J_hat | oracle J_hat | ours recall | oracle recall | oracle unseen | hidden |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        u, o = r["ours"], r["oracle"]
        lines.append(
            f"| {r['environment']} | {r['robots']} | {r['seen']:.3f} | {u['J_true']:.4f} | {o['J_true']:.4f} | {u['J_hat']:.4f} | {o['J_hat']:.4f} "
            f"| {u['recall']:.3f} | {o['recall']:.3f} | {o['unseen']:.3f} | {'yes' if r['hidden'] else ''} |"
        )
    return lines


def run(out: Path, names: list[str], *, at: int = 300, workers: int = 2, wall_lines: bool = False, command: str = "python -m bench model") -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    jobs = [(n, at, wall_lines) for n in names]
    results: Iterable[dict[str, Any]]
    with contextlib.ExitStack() as stack:
        if workers > 1:
            results = stack.enter_context(multiprocessing.get_context("spawn").Pool(workers)).imap_unordered(_measure_at, jobs)
        else:
            results = map(_measure_at, jobs)  # in this process
        for i, row in enumerate(results, 1):
            rows.append(row)
            u, o = row["ours"], row["oracle"]
            print(f"[{i}/{len(names)}] {row['environment']}: J_true {u['J_true']:.4f} vs oracle {o['J_true']:.4f}; recall {u['recall']:.3f} vs {o['recall']:.3f}", file=sys.stderr, flush=True)
    rows.sort(key=lambda r: names.index(r["environment"]))
    result = {"command": command, "platform": platform.platform(), "wall_s": round(time.perf_counter() - t0, 1), "rows": rows}
    (out / "model.json").write_text(json.dumps(result, indent=1))
    gap = [r for r in rows if r["oracle"]["J_true"] > (1 + SWITCH) * r["ours"]["J_true"]]
    hidden = [r["environment"] for r in rows if r["hidden"]]
    text = [
        f"Generated by `{command}` on {result['platform']} in {result['wall_s']:.0f} s; written by bench/model.py from model.json, do not edit.",
        "",
        f"explore (noiseless, seed 1{', wall lines on' if wall_lines else ''}) at step {at} against an offline oracle seeded from its targets. J_hat is what the controller's learned visibility model "
        "gives a placement (known cells, a fraction of the free area); recall the share of the truly visible cells its rays reach; "
        "unseen the share of the oracle's truly visible cells the team has not seen yet.",
        "",
        f"Mean recall: {np.mean([r['ours']['recall'] for r in rows]):.3f} at explore's targets, {np.mean([r['oracle']['recall'] for r in rows]):.3f} at the oracle's placement.",
        f"The oracle's placement is truly better by more than {SWITCH:.0%} in {len(gap)} of {len(rows)} environments; "
        f"in {len(hidden)} of them the model does not rank it {SWITCH:.0%} higher (hidden): {', '.join(hidden) or '–'}.",
        "",
        *_table(rows),
        "",
    ]
    (out / "model.md").write_text("\n".join(text))
    return result


def _measure_at(job: tuple[str, int, bool]) -> dict[str, Any]:
    name, at, wall_lines = job
    return measure(name, at, wall_lines=wall_lines)
