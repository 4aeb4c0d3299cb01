"""swarm report's figures: obstacles over coverage, a colour per robot, J_true with noise, stopped runs said so."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import shapely

from logs.report import RunData, animate, colour, draw
from swarm.domain.scenario import SensorSettings, load_scenario


def _ring_run(k: int = 5, **kw: object) -> RunData:
    """obstacles3 with its first obstacle wholly inside the monitored area (two U-shaped polygons round it)."""
    sc = load_scenario("obstacles3")
    ob = shapely.Polygon(sc.obstacles[0])
    x0, y0, x1, y1 = ob.bounds
    cy = 0.5 * (y0 + y1)
    around = shapely.box(x0 - 1.0, y0 - 1.0, x1 + 1.0, y1 + 1.0).difference(ob)
    halves = [around.intersection(shapely.box(x0 - 2, y0 - 2, x1 + 2, cy + 0.2)), around.intersection(shapely.box(x0 - 2, cy - 0.2, x1 + 2, y1 + 2))]
    polys = [np.asarray(h.exterior.coords)[:-1] for h in halves] + [np.asarray(sc.starts[2] + 0.5 * np.array([[0, 0], [1, 0], [0, 1]]))]
    M = len(sc.ids)
    positions = np.repeat(sc.starts[None], k, axis=0) + np.linspace(0.0, 1.0, k)[:, None, None] * np.ones((1, M, 2))
    fields = {"scenario": sc, "J": [0.1 * (i + 1) / k for i in range(k)], "positions": positions, "polygons": [polys] * k, "title": "ring"}
    fields.update(kw)
    return RunData(**fields)  # type: ignore[arg-type]


def _pixel(fig: plt.Figure, ax: plt.Axes, xy: tuple[float, float]) -> np.ndarray:
    fig.canvas.draw()
    buf = np.asarray(fig.canvas.buffer_rgba())
    px, py = ax.transData.transform(xy)
    return buf[int(round(buf.shape[0] - py)), int(round(px)), :3]


def test_an_obstacle_wholly_inside_the_monitored_area_is_drawn_as_an_obstacle_not_as_floor() -> None:
    run = _ring_run()
    fig = draw(run)
    try:
        ax = fig.axes[0]
        c = shapely.Polygon(run.scenario.obstacles[0]).representative_point()
        assert np.all(np.abs(_pixel(fig, ax, (c.x, c.y)).astype(int) - 89) <= 3)  # the obstacles' grey (0.35)
        # The monitored ring itself is tinted, not white and not grey.
        x0, y0, _, _ = shapely.Polygon(run.scenario.obstacles[0]).bounds
        ring = _pixel(fig, ax, (x0 - 0.5, c.y)).astype(int)
        assert ring[2] > ring[0] + 20
    finally:
        plt.close(fig)


def test_each_robot_has_its_own_colour_from_path_to_label() -> None:
    run = _ring_run()
    fig = draw(run)
    try:
        ax = fig.axes[0]
        paths = [ln for ln in ax.lines if ln.get_zorder() == 4]
        assert len(paths) == len(run.scenario.ids)
        assert len({tuple(ln.get_color()) for ln in paths}) == len(paths)
        assert [tuple(ln.get_color()) for ln in paths] == [colour(i) for i in range(len(paths))]
        labels = [t.get_text() for t in ax.texts]
        assert labels == [f"{rid} ({r:g} m)" for rid, r in zip(run.scenario.ids, run.scenario.ranges)]
        assert ax.get_legend() is not None
    finally:
        plt.close(fig)


def test_a_run_that_stopped_early_says_so_and_a_whole_one_says_final() -> None:
    short = _ring_run(k=5)
    assert short.planned == short.scenario.optimizer.iterations > 5
    fig = draw(short)
    try:
        assert "stopped at iteration 5 of" in fig.axes[0].get_title() and "final" not in fig.axes[0].get_title()
        assert "stopped at iteration 5 of" in fig.axes[1].get_title()
    finally:
        plt.close(fig)
    whole = _ring_run(k=5, scenario=load_scenario("obstacles3").replace(iterations=5))
    fig = draw(whole)
    try:
        assert "final J" in fig.axes[0].get_title()
    finally:
        plt.close(fig)


def test_with_noise_both_J_and_J_true_are_plotted() -> None:
    sc = dataclasses.replace(load_scenario("obstacles3"), sensor=SensorSettings(0.05, 0.05))
    run = _ring_run(scenario=sc, J_true=[0.05] * 5)
    fig = draw(run)
    try:
        _, labels = fig.axes[1].get_legend_handles_labels()
        assert len(labels) == 2 and any("J_true" in s for s in labels)
    finally:
        plt.close(fig)
    fig = draw(_ring_run())
    try:
        assert fig.axes[1].get_legend_handles_labels()[1] == ["J measured"]
    finally:
        plt.close(fig)


def test_the_animation_is_a_gif(tmp_path: Path) -> None:
    out = animate(_ring_run(), tmp_path / "a.gif", frames=3)
    assert out.read_bytes()[:6] == b"GIF89a"


def test_J_true_of_some_steps_only_is_drawn_at_those_steps() -> None:
    sc = dataclasses.replace(load_scenario("obstacles3"), sensor=SensorSettings(0.05, 0.05))
    run = _ring_run(scenario=sc, J_true=[0.05, 0.06, 0.07], true_steps=[0, 2, 4])
    fig = draw(run)
    try:
        (line,) = [ln for ln in fig.axes[1].lines if "J_true" in str(ln.get_label())]
        assert line.get_xdata().tolist() == [1, 3, 5]  # iterations are 1-based, steps 0-based
    finally:
        plt.close(fig)


def test_a_summary_run_with_its_iterations_overridden_is_whole_not_stopped(tmp_path: Path) -> None:
    import json

    from logs.report import load_run

    sc = load_scenario("obstacles3")
    positions = np.repeat(sc.starts[None], 5, axis=0).tolist()
    summary = {"scenario": "obstacles3", "algorithm": "explore", "seed": 1, "iterations": 5, "positions": positions, "J": [0.1] * 5}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    run = load_run(tmp_path / "summary.json")
    assert run.planned == 5 and not run.interrupted  # the scenario says 300; the run was asked for 5
    summary["iterations"] = 9
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    assert load_run(tmp_path / "summary.json").interrupted
