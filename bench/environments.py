"""Benchmark environments: the generated families (:mod:`swarm.app.generate`) and their seed splits.

``TUNE_SEEDS`` are the environments a method may be tuned on (0-4 from the
start, 5-9 added once 0-4 were nearly all met); ``TEST_SEEDS`` are held out (8
per family, 24 in all) and are only run for the final figures.
``python -m bench.environments`` draws the first five tuning seeds into
bench/results/environments.png.
"""

from __future__ import annotations

import sys
from pathlib import Path

from swarm.app.generate import FAMILIES, families, generate, generate_toml
from swarm.domain.scenario import Scenario

__all__ = ["FAMILIES", "TEST_SEEDS", "TUNE_SEEDS", "environments", "families", "gallery", "generate", "generate_toml"]

TUNE_SEEDS = range(10)
TEST_SEEDS = range(100, 108)


def environments(split: str) -> list[tuple[str, int]]:
    """(family, seed) of every environment in ``split`` ("tune" or "test")."""
    seeds = {"tune": TUNE_SEEDS, "test": TEST_SEEDS}[split]
    return [(f, s) for f in FAMILIES for s in seeds]


def _draw(ax, sc: Scenario) -> None:  # type: ignore[no-untyped-def]
    import matplotlib.patches as mpatches
    import numpy as np

    ax.add_patch(mpatches.Polygon(sc.boundary, closed=True, fc="#f4f4f0", ec="k", lw=1.2))
    for o in sc.obstacles:
        ax.add_patch(mpatches.Polygon(o, closed=True, fc="#555555", ec="#333333", lw=0.4))
    x = sc.starts
    for (px, py), r in zip(x, sc.ranges):
        ax.add_patch(mpatches.Circle((px, py), r, fc="none", ec="tab:blue", lw=0.5, alpha=0.5))
    ax.plot(x[:, 0], x[:, 1], "o", ms=2.5, color="tab:red")
    b = sc.boundary
    ax.set_xlim(b[:, 0].min() - 0.5, b[:, 0].max() + 0.5)
    ax.set_ylim(b[:, 1].min() - 0.5, b[:, 1].max() + 0.5)
    ax.set_aspect("equal")
    ax.set_axis_off()
    area = sc.world().area
    ratio = float(np.sum(np.pi * sc.ranges**2)) / area
    ax.set_title(f"{sc.name}: {len(sc.robots)} robots, {area:.0f} m², disks {ratio:.0%}", fontsize=7)


def gallery(out: str | Path = "bench/results/environments.png", *, seeds: range = range(5)) -> Path:
    """A PNG with one panel per (family, tuning seed): walls, starts (red) and their ranges (blue)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(FAMILIES), len(seeds), figsize=(3.2 * len(seeds), 3.0 * len(FAMILIES)), squeeze=False)
    for row, fam in zip(axes, FAMILIES):
        for ax, seed in zip(row, seeds):
            _draw(ax, generate(fam, seed))
    fig.suptitle("Generated tuning environments (red: starts, blue: sensing ranges at the start)", fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


if __name__ == "__main__":
    print(gallery(*sys.argv[1:2]))
