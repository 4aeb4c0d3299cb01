"""``swarm report``: the figure of a run, from its MCAP or its summary.json.

Left: the environment (boundary, filled obstacles), each robot's trajectory
(start green, path red, end blue), and the final monitored area (union of
the visibility polygons, translucent). Right: J over the iterations. Optional
GIF of the coverage evolving.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402

from logs.reader import read_recording  # noqa: E402
from logs.replay import parse_run, scenario_of  # noqa: E402
from swarm.domain.errors import LogError, SwarmError  # noqa: E402
from swarm.domain.geometry import as_polygon, visibility_polygon  # noqa: E402
from swarm.domain.scenario import Scenario, load_scenario, parse_scenario  # noqa: E402

__all__ = ["RunData", "animate", "check_animation_path", "figure", "load_run"]


@dataclass
class RunData:
    scenario: Scenario
    J: list[float]
    positions: np.ndarray  # (K, M, 2) metres
    polygons: list[list[np.ndarray]]  # per step, per robot: (n, 2) metres
    title: str


def load_run(path: str | Path) -> RunData:
    """A run from ``run.mcap`` (what the robots reported) or ``summary.json`` (polygons recomputed)."""
    p = Path(path)
    if p.suffix == ".json":
        try:
            s = json.loads(p.read_text())
            if "scenario_toml" in s:
                sc = parse_scenario(s["scenario_toml"], source=f"{p} (scenario_toml)", default_name=str(s["scenario"]))
            else:  # a summary from before the scenario was stored in it: a built-in name or a path
                sc = load_scenario(s["scenario"])
            sc = sc.replace(seed=s.get("seed"))
            positions = np.asarray(s["positions"], dtype=float)
            J = [float(v) for v in s["J"]]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise LogError(f"{p}: not a readable summary.json: {exc}") from exc
        world = sc.world()
        polygons = [[visibility_polygon(world, x, r) for x, r in zip(positions[-1], sc.ranges)]]
        return RunData(sc, J, positions, polygons, f"{sc.name} ({s.get('algorithm', '?')}, seed {s.get('seed', '?')})")
    rec = read_recording(p)
    sc = scenario_of(rec)
    log = parse_run(rec)
    ids = sc.ids
    steps = [k for k in log.steps if all(rid in log.states.get(k, {}) for rid in ids)]
    if not steps:
        raise LogError(f"{p}: no complete step recorded")
    positions = np.array([[log.states[k][rid].pose for rid in ids] for k in steps], dtype=float)
    polygons = [[log.states[k][rid].polygon for rid in ids] for k in steps]
    J = [log.targets[k].J for k in steps]
    return RunData(sc, J, positions, polygons, f"{sc.name} ({sc.optimizer.algorithm}, seed {sc.seed})")


def _draw_environment(ax: Axes, sc: Scenario) -> None:
    b = np.vstack([sc.boundary, sc.boundary[:1]])
    ax.plot(b[:, 0], b[:, 1], color="black", lw=1.5)
    for i, o in enumerate(sc.obstacles):
        ax.fill(o[:, 0], o[:, 1], color="0.35", label="obstacles" if i == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _draw_coverage(ax: Axes, polygons: list[np.ndarray], *, label: str | None) -> None:
    union = shapely.union_all([g if g.is_valid else shapely.make_valid(g) for g in (as_polygon(v) for v in polygons) if not g.is_empty])
    geoms = getattr(union, "geoms", [union])
    for i, g in enumerate(geoms):
        if g.geom_type != "Polygon" or g.is_empty:
            continue
        x, y = g.exterior.xy
        ax.fill(x, y, color="tab:cyan", alpha=0.35, lw=0, label=label if i == 0 else None)
        for hole in g.interiors:
            hx, hy = hole.xy
            ax.fill(hx, hy, color="white", lw=0)


def figure(run: RunData, out: str | Path) -> Path:
    """Write the two-panel figure to ``out`` (PNG, SVG or PDF by suffix)."""
    fig, (ax, axj) = plt.subplots(1, 2, figsize=(13, 5.6), gridspec_kw={"width_ratios": [1.15, 1]})
    _draw_environment(ax, run.scenario)
    _draw_coverage(ax, run.polygons[-1], label="monitored at the end")
    for i, rid in enumerate(run.scenario.ids):
        path = run.positions[:, i]
        ax.plot(path[:, 0], path[:, 1], color="tab:red", lw=1.0, label="trajectories" if i == 0 else None)
        ax.plot(*path[0], "o", color="tab:green", ms=6, label="start" if i == 0 else None)
        ax.plot(*path[-1], "o", color="tab:blue", ms=7, label="end" if i == 0 else None)
        ax.annotate(rid, path[-1], textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=5, fontsize=8, frameon=False)
    ax.set_title(f"{run.title}: final J = {run.J[-1]:.3f}")
    axj.plot(np.arange(len(run.J)), run.J, color="tab:blue", lw=1.5, label="J measured")
    axj.set_xlabel("iteration")
    axj.set_ylabel("J (fraction of free area monitored)")
    axj.set_ylim(0, 1.02)
    axj.grid(alpha=0.3)
    axj.legend(loc="lower right")
    axj.set_title(f"coverage over {len(run.J)} iterations (best {max(run.J):.3f})")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out, dpi=110)
    except (ValueError, OSError) as exc:
        raise SwarmError(f"-o {out}: cannot write the figure: {exc}") from exc
    finally:
        plt.close(fig)
    return out


def check_animation_path(out: str | Path) -> str:
    """The animation format of ``out`` (".gif", or ".mp4" when ffmpeg is there); SwarmError otherwise."""
    suffix = Path(out).suffix.lower()
    if suffix == ".mp4":
        import shutil

        if shutil.which("ffmpeg") is None:
            raise SwarmError(f"--animate {out}: writing MP4 needs ffmpeg on the PATH, which this machine does not have; write a .gif instead")
    elif suffix != ".gif":
        raise SwarmError(f"--animate {out}: unknown animation format {suffix or '(no suffix)'!r}; use .gif (or .mp4 with ffmpeg)")
    return suffix


def animate(run: RunData, out: str | Path, *, frames: int = 60) -> Path:
    """A GIF of the monitored area over the run (needs the polygons of every step: MCAP input)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    if len(run.polygons) < 2:
        raise SwarmError("--animate needs a run.mcap (a summary.json holds no per-step polygons)")
    suffix = check_animation_path(out)
    idx = np.unique(np.linspace(0, len(run.polygons) - 1, min(frames, len(run.polygons))).astype(int))
    fig, ax = plt.subplots(figsize=(6, 5.5))

    def draw(n: int) -> None:
        k = int(idx[n])
        ax.clear()
        _draw_environment(ax, run.scenario)
        _draw_coverage(ax, run.polygons[k], label=None)
        ax.plot(run.positions[: k + 1, :, 0], run.positions[: k + 1, :, 1], color="tab:red", lw=0.8)
        ax.plot(run.positions[k, :, 0], run.positions[k, :, 1], "o", color="tab:blue")
        ax.set_title(f"{run.title}: step {k}, J = {run.J[k]:.3f}")

    anim = FuncAnimation(fig, draw, frames=len(idx))
    out = Path(out)
    if suffix == ".mp4":
        from matplotlib.animation import FFMpegWriter

        anim.save(out, writer=FFMpegWriter(fps=8))
    else:
        anim.save(out, writer=PillowWriter(fps=8))
    plt.close(fig)
    return out
