"""``swarm report``: the figure of a run, from its MCAP or its summary.json.

Left: the environment (boundary, obstacles drawn over everything else), the
final monitored area (union of the visibility polygons, translucent; a hole in
it is unwatched floor), and per robot, in its own colour: its path from a
hollow start marker to a filled end marker, its final visibility polygon and
its range circle, labelled with its id and range. Right: J over the
iterations, and with sensor noise also J_true, the noiseless J at the
reported poses. A run that stopped early says so in both titles. Optional
GIF (or MP4 with ffmpeg) of the coverage evolving, with the same colours.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, PathPatch  # noqa: E402
from matplotlib.path import Path as MplPath  # noqa: E402

from logs.reader import read_recording  # noqa: E402
from logs.replay import parse_run, scenario_of  # noqa: E402
from swarm.domain.errors import LogError, SwarmError  # noqa: E402
from swarm.domain.geometry import as_polygon, coverage, visibility_polygon  # noqa: E402
from swarm.domain.scenario import Scenario, load_scenario, parse_scenario  # noqa: E402

__all__ = ["RunData", "animate", "check_animation_path", "colour", "draw", "figure", "load_run"]


@dataclass
class RunData:
    scenario: Scenario
    J: list[float]
    positions: np.ndarray  # (K, M, 2) metres
    polygons: list[list[np.ndarray]]  # per step, per robot: (n, 2) metres
    title: str
    J_true: list[float] | None = None  # with sensor noise: the noiseless J at the reported poses
    true_steps: list[int] | None = None  # the (0-based) steps J_true is of; None: every step

    @property
    def planned(self) -> int:
        """Iterations the scenario asked for."""
        return int(self.scenario.optimizer.iterations)

    @property
    def interrupted(self) -> bool:
        return len(self.J) < self.planned


def _noisy(sc: Scenario) -> bool:
    return sc.sensor.pose_noise > 0 or sc.sensor.range_noise > 0


_TRUE_POINTS = 1000  # most steps J_true is recomputed at for a figure (a visibility polygon per robot each)


def _true_J(sc: Scenario, positions: np.ndarray, steps: Sequence[int]) -> list[float]:
    """Noiseless J of the positions ((K, M, 2) metres) at ``steps``, from the scenario's map."""
    world = sc.world()
    return [coverage([visibility_polygon(world, x, r) for x, r in zip(positions[k], sc.ranges)], world.area, positions[k]) for k in steps]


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
            sc = sc.replace(seed=s.get("seed"), iterations=int(s.get("iterations", sc.optimizer.iterations)))  # the run's, overrides included
            positions = np.asarray(s["positions"], dtype=float)
            J = [float(v) for v in s["J"]]
            J_true = [float(v) for v in s["J_true"]] if _noisy(sc) and len(s.get("J_true") or []) == len(J) else None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise LogError(f"{p}: not a readable summary.json: {exc}") from exc
        world = sc.world()
        polygons = [[visibility_polygon(world, x, r) for x, r in zip(positions[-1], sc.ranges)]]
        return RunData(sc, J, positions, polygons, f"{sc.name} ({s.get('algorithm', '?')}, seed {s.get('seed', '?')})", J_true)
    rec = read_recording(p)
    sc = scenario_of(rec)
    log = parse_run(rec)
    ids = sc.ids
    measured = {k: t.J for k, t in log.targets.items()} or {k: c.J for k, c in log.coverage.items()}  # a distributed run: the monitor's
    steps = [k for k in sorted(measured) if all(rid in log.states.get(k, {}) for rid in ids)]
    if not steps:
        raise LogError(f"{p}: no complete step recorded")
    positions = np.array([[log.states[k][rid].pose for rid in ids] for k in steps], dtype=float)
    polygons = [[log.states[k][rid].polygon for rid in ids] for k in steps]
    J = [measured[k] for k in steps]
    how = f"distributed {sc.optimizer.algorithm}" if log.decisions and not log.targets else sc.optimizer.algorithm
    if not _noisy(sc):
        return RunData(sc, J, positions, polygons, f"{sc.name} ({how}, seed {sc.seed})")
    # A long run's J_true at evenly spread steps: the curve reads the same, the figure stays quick.
    at = np.unique(np.linspace(0, len(steps) - 1, min(len(steps), _TRUE_POINTS)).astype(int)).tolist()
    return RunData(sc, J, positions, polygons, f"{sc.name} ({how}, seed {sc.seed})", _true_J(sc, positions, at), at)


def colour(i: int) -> tuple[float, float, float, float]:
    """Robot i's colour, the same in every figure and frame."""
    return plt.get_cmap("tab10")(i % 10)


def _draw_environment(ax: Axes, sc: Scenario) -> None:
    """Boundary and obstacles, above everything drawn before or after them."""
    b = np.vstack([sc.boundary, sc.boundary[:1]])
    ax.plot(b[:, 0], b[:, 1], color="black", lw=1.5, zorder=8)
    for o in sc.obstacles:
        ax.fill(o[:, 0], o[:, 1], color="0.35", lw=0, zorder=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _draw_coverage(ax: Axes, polygons: list[np.ndarray]) -> None:
    """The union of the polygons, its holes left open (they are unwatched floor or obstacles)."""
    union = shapely.union_all([g if g.is_valid else shapely.make_valid(g) for g in (as_polygon(v) for v in polygons) if not g.is_empty])
    for g in getattr(union, "geoms", [union]):
        if g.geom_type != "Polygon" or g.is_empty:
            continue
        rings = [np.asarray(g.exterior.coords)] + [np.asarray(h.coords) for h in g.interiors]
        verts = np.concatenate(rings)
        codes = np.concatenate([[MplPath.MOVETO] + [MplPath.LINETO] * (len(r) - 2) + [MplPath.CLOSEPOLY] for r in rings])
        ax.add_patch(PathPatch(MplPath(verts, codes), facecolor="tab:cyan", alpha=0.3, lw=0, zorder=1))


def _draw_robots(ax: Axes, run: RunData, k: int) -> None:
    """Each robot in its colour: path up to step k, start and step-k markers, visibility polygon and range circle at k."""
    th = np.linspace(0.0, 2.0 * np.pi, 97)
    for i, (rid, r) in enumerate(zip(run.scenario.ids, run.scenario.ranges)):
        c = colour(i)
        path = run.positions[: k + 1, i]
        ax.plot(path[:, 0], path[:, 1], color=c, lw=1.1, alpha=0.85, zorder=4)
        ax.plot(*path[0], "o", mfc="white", mec=c, mew=1.5, ms=6, zorder=5)
        poly = np.asarray(run.polygons[min(k, len(run.polygons) - 1)][i], dtype=float)
        if len(poly) >= 3:
            loop = np.vstack([poly, poly[:1]])
            ax.plot(loop[:, 0], loop[:, 1], color=c, lw=0.8, zorder=3)
        x = path[-1]
        ax.plot(x[0] + r * np.cos(th), x[1] + r * np.sin(th), color=c, lw=0.7, ls="--", alpha=0.7, zorder=3)
        ax.plot(*x, "o", color=c, mec="black", mew=0.8, ms=7, zorder=9)
        ax.annotate(
            f"{rid} ({r:g} m)", x, textcoords="offset points", xytext=(6, 6), fontsize=7.5, zorder=10,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": c, "lw": 0.8, "alpha": 0.9},
        )


def _legend(ax: Axes, *, end: str) -> None:
    handles = [
        Patch(color="0.35", label="obstacles"),
        Patch(color="tab:cyan", alpha=0.3, label="monitored"),
        Line2D([], [], color="0.3", lw=1.1, label="path (a colour per robot)"),
        Line2D([], [], marker="o", ls="", mfc="white", mec="0.3", mew=1.5, label="start"),
        Line2D([], [], marker="o", ls="", color="0.3", mec="black", label=end),
        Line2D([], [], color="0.3", lw=0.8, label="visibility polygon"),
        Line2D([], [], color="0.3", lw=0.7, ls="--", label="range"),
    ]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=4, fontsize=8, frameon=False)


def _stopped(run: RunData) -> str:
    return f"stopped at iteration {len(run.J)} of {run.planned}" if run.interrupted else f"{len(run.J)} iterations"


def draw(run: RunData) -> Figure:
    """The two-panel figure of ``run`` (see the module docstring)."""
    fig, (ax, axj) = plt.subplots(1, 2, figsize=(13, 5.8), gridspec_kw={"width_ratios": [1.15, 1]})
    _draw_environment(ax, run.scenario)
    _draw_coverage(ax, run.polygons[-1])
    _draw_robots(ax, run, len(run.positions) - 1)
    _legend(ax, end="end")
    if run.interrupted:
        ax.set_title(f"{run.title}: {_stopped(run)}, last J = {run.J[-1]:.3f}")
    else:
        ax.set_title(f"{run.title}: final J = {run.J[-1]:.3f}")
    steps = np.arange(1, len(run.J) + 1)
    axj.plot(steps, run.J, color="tab:blue", lw=1.5, label="J measured (noisy sensors)" if run.J_true is not None else "J measured")
    if run.J_true is not None:
        at = np.arange(len(run.J_true)) if run.true_steps is None else np.asarray(run.true_steps)
        axj.plot(at + 1, run.J_true, color="black", lw=1.0, label="J_true (noiseless, at the reported poses)")
    axj.set_xlabel("iteration")
    axj.set_ylabel("J (fraction of free area monitored)")
    axj.set_ylim(0, 1.02)
    axj.set_xlim(0, max(run.planned, len(run.J)))
    axj.grid(alpha=0.3)
    axj.legend(loc="lower right", fontsize=8)
    axj.set_title(f"coverage, {_stopped(run)} (best J {max(run.J):.3f})")
    fig.tight_layout()
    return fig


def figure(run: RunData, out: str | Path) -> Path:
    """Write the two-panel figure to ``out`` (PNG, SVG or PDF by suffix)."""
    fig = draw(run)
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
    fig, ax = plt.subplots(figsize=(6.5, 6.5))

    frame_true = None if run.J_true is None else _true_J(run.scenario, run.positions, idx.tolist())
    lo = np.min(run.scenario.boundary, axis=0)
    hi = np.max(run.scenario.boundary, axis=0)
    pad = 0.03 * float(np.max(hi - lo))

    def frame(n: int) -> None:
        k = int(idx[n])
        ax.clear()
        _draw_environment(ax, run.scenario)
        _draw_coverage(ax, run.polygons[k])
        _draw_robots(ax, run, k)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        _legend(ax, end="now")
        true = f", J_true = {frame_true[n]:.3f}" if frame_true is not None else ""
        ax.set_title(f"{run.title}\niteration {k + 1} of {run.planned}: J = {run.J[k]:.3f}{true}", fontsize=9)
        fig.tight_layout()

    anim = FuncAnimation(fig, frame, frames=len(idx))
    out = Path(out)
    if suffix == ".mp4":
        from matplotlib.animation import FFMpegWriter

        anim.save(out, writer=FFMpegWriter(fps=8))
    else:
        anim.save(out, writer=PillowWriter(fps=8))
    plt.close(fig)
    return out
