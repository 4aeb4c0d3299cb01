"""``python -m bench.figures [ENV]``: the team finding the rooms of an office, explore against CAO.

One noiseless ``swarm sim`` per controller on a generated office (default
``office100``, from the held-out set), then a figure: per controller, the
region the team has seen by a few steps (the union of every visibility polygon
reported so far; darker = seen earlier), each robot's trajectory in its own colour,
and the area monitored at the end; and J over the steps for both. The polygons
are recomputed from the recorded true positions, which for a noiseless run is
exactly what the robots reported.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import shapely

from bench.quality import environment
from swarm.app.sim import SimResult, simulate
from swarm.domain.geometry import as_polygon, visibility_polygon
from swarm.domain.scenario import Scenario

__all__ = ["exploration_figure"]

SNAPSHOTS = (50, 150)
SHADES = ("#deebf7", "#9ecae1", "#4292c6")  # seen by the end, by step 150, by step 50


def _union(polys: list[np.ndarray]) -> shapely.Geometry:
    return shapely.union_all([as_polygon(p).buffer(0) for p in polys if len(p) >= 3])


def _fill(ax, geom: shapely.Geometry, **kw) -> None:  # type: ignore[no-untyped-def]
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MPath

    for g in getattr(geom, "geoms", [geom]):
        if g.geom_type != "Polygon" or g.is_empty:
            continue
        rings = [np.asarray(g.exterior.coords), *(np.asarray(r.coords) for r in g.interiors)]
        verts = np.concatenate(rings)
        codes = np.concatenate([[MPath.MOVETO] + [MPath.LINETO] * (len(r) - 2) + [MPath.CLOSEPOLY] for r in rings])
        ax.add_patch(PathPatch(MPath(verts, codes), **kw))


def _panel(ax, sc: Scenario, res: SimResult, label: str) -> None:  # type: ignore[no-untyped-def]
    world = sc.world()
    pos = np.array(res.positions)  # (K, M, 2)
    K = len(pos)
    # The region seen by each snapshot step: the latest (largest) drawn first and lightest.
    snaps = [k for k in SNAPSHOTS if k < K] + [K]
    seen: list[np.ndarray] = []
    regions = []
    last = 0
    for snap in snaps:
        for k in range(last, snap, 2):
            seen += [visibility_polygon(world, p, r) for p, r in zip(pos[k], sc.ranges)]
        last = snap
        regions.append(_union(seen))
    for region, shade in zip(reversed(regions), SHADES[-len(regions):]):
        _fill(ax, region, fc=shade, ec="none", zorder=1)
    final = _union([visibility_polygon(world, p, r) for p, r in zip(pos[-1], sc.ranges)])
    _fill(ax, final, fc="#fdae6b", ec="#e6550d", lw=0.6, alpha=0.8, zorder=2)
    for o in sc.obstacles:
        ax.fill(o[:, 0], o[:, 1], color="0.25", lw=0, zorder=3)
    b = np.vstack([sc.boundary, sc.boundary[:1]])
    ax.plot(b[:, 0], b[:, 1], color="black", lw=1.4, zorder=4)
    colours = [f"C{i}" for i in range(len(sc.robots))]
    for i, rid in enumerate(sc.ids):
        ax.plot(pos[:, i, 0], pos[:, i, 1], color=colours[i], lw=1.0, zorder=5)
        ax.plot(*pos[-1, i], "o", color=colours[i], mec="black", ms=6, zorder=6)
        ax.annotate(rid, pos[-1, i], textcoords="offset points", xytext=(4, 4), fontsize=6.5, zorder=7)
    ax.plot(*pos[0, 0], "*", color="black", ms=11, zorder=6)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{label}: J_true at step {K} = {res.J_true[-1]:.3f}", fontsize=9)


def exploration_figure(env: str = "office100", *, algorithms: tuple[str, ...] = ("explore", "cao"), iterations: int = 300, seed: int = 1, out: str | Path = "docs/office_explore.png") -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    sc = environment(env).replace(iterations=iterations, seed=seed)
    runs = {a: simulate(sc.replace(algorithm=a)) for a in algorithms}
    fig = Figure(figsize=(5.2 * len(algorithms) + 4.2, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(algorithms) + 1, gridspec_kw={"width_ratios": [1.3] * len(algorithms) + [1]})
    for ax, (a, res) in zip(axes, runs.items()):
        _panel(ax, sc, res, a)
    legend = [Patch(fc=SHADES[2], label=f"seen by step {SNAPSHOTS[0]}"), Patch(fc=SHADES[1], label=f"seen by step {SNAPSHOTS[1]}")]
    legend += [Patch(fc=SHADES[0], label=f"seen by step {iterations}")]
    legend += [Patch(fc="#fdae6b", ec="#e6550d", label="monitored at the end"), Patch(fc="0.25", label="walls (unknown to the controllers)")]
    axes[0].legend(handles=legend, loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=3, fontsize=7, frameon=False)
    axj = axes[-1]
    for a, res in runs.items():
        axj.plot(np.arange(1, len(res.J_true) + 1), res.J_true, lw=1.5, label=a)
    axj.set_xlabel("step")
    axj.set_ylabel("J_true (fraction of free area monitored)")
    axj.set_ylim(0, 1.02)
    axj.grid(alpha=0.3)
    axj.legend(loc="lower right", fontsize=8)
    axj.set_title("coverage over the steps", fontsize=9)
    team = ", ".join(f"{rid} {r:.1f} m" for rid, r in zip(sc.ids, sc.ranges))
    fig.suptitle(f"{sc.name}: {len(sc.robots)} robots start together (star), ranges {team}; seed {seed}, noiseless, at most {sc.max_step} m per step", fontsize=9)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.figures", description="The exploration figure: what the team has seen by steps 50, 150 and the last, each robot's path, and what it watches at the end, for explore and CAO.")
    ap.add_argument("environment", nargs="?", default="office100", help="a built-in name or FAMILY+SEED, e.g. office100 (default)")
    ap.add_argument("--iterations", type=int, default=300, help="steps (default 300)")
    ap.add_argument("--seed", type=int, default=1, help="run seed (default 1)")
    ap.add_argument("--out", default="docs/office_explore.png", help="PNG to write (default docs/office_explore.png)")
    args = ap.parse_args(argv)
    if args.iterations < max(SNAPSHOTS) + 1:
        ap.error(f"--iterations must be more than {max(SNAPSHOTS)} (the figure shows what was seen by step {max(SNAPSHOTS)})")
    try:
        print(exploration_figure(args.environment, iterations=args.iterations, seed=args.seed, out=args.out))
    except ValueError as e:
        print(f"python -m bench.figures: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
