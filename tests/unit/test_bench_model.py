"""What ``python -m bench model`` measures: explore's learned visibility model against the truth."""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import pytest

import bench.__main__
from bench import model


@functools.cache
def _convex() -> dict[str, Any]:
    return model.measure("convex", at=60)


def test_the_oracle_placement_is_at_least_as_good_as_the_targets_it_was_seeded_from() -> None:
    r = _convex()
    assert 0.0 < r["ours"]["J_true"] <= r["oracle"]["J_true"] + 1e-9 <= 1.0 + 1e-9


def test_on_an_open_floor_seen_whole_the_model_is_the_truth_up_to_the_grid() -> None:
    # convex has no obstacle: every ray reaches its range, so only the cells' edges differ;
    # J_hat counts the boundary's wall cells at half their area (about 4% of a 10 m square).
    r = _convex()
    assert r["seen"] > 0.9
    for side in ("ours", "oracle"):
        assert r[side]["recall"] > 0.97, r[side]
        assert r[side]["unseen"] < 0.03, r[side]
        assert abs(r[side]["J_hat"] - r[side]["J_true"]) < 0.05, r[side]
    assert r["hidden"] is False


def test_run_writes_json_and_md_with_a_row_per_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(model, "_measure_at", _fake)
    model.run(tmp_path, ["convex", "office0"], at=5, workers=1, command="python -m bench model --test")
    data = json.loads((tmp_path / "model.json").read_text())
    assert [r["environment"] for r in data["rows"]] == ["convex", "office0"]
    md = (tmp_path / "model.md").read_text()
    assert "python -m bench model --test" in md and "| office0 | 5 |" in md
    assert "in 1 of them the model does not rank it 1% higher (hidden): office0" in md


def _fake(job: tuple[str, int, bool]) -> dict[str, Any]:
    name, at, wall_lines = job
    worse = name == "office0"  # truly 5% better, and the model ranks it lower: hidden
    ours = {"positions": [[0.0, 0.0]], "J_true": 0.80, "J_hat": 0.79, "recall": 0.99, "unseen": 0.0}
    oracle = {**ours, "J_true": 0.84 if worse else 0.80, "J_hat": 0.78 if worse else 0.79, "recall": 0.9}
    return {"environment": name, "robots": 5, "at": at, "wall_lines": wall_lines, "seen": 0.95, "ours": ours, "oracle": oracle, "hidden": worse}


def test_wall_lines_reach_the_explorer_and_are_named_in_the_results(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[str, int, bool]] = []
    monkeypatch.setattr(model, "_measure_at", lambda job: (seen.append(job), _fake(job))[1])
    bench.__main__.main(["model", "--environments", "convex", "--at", "5", "--workers", "1", "--wall-lines", "--out", str(tmp_path)])
    assert seen == [("convex", 5, True)]
    assert "seed 1, wall lines on) at step 5" in (tmp_path / "model.md").read_text()
    r = model.measure("convex", at=20, wall_lines=True)
    assert r["wall_lines"] is True and r["ours"]["recall"] > 0.9


def test_a_bad_environment_name_or_step_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        bench.__main__.main(["model", "--environments", "office9,nowhere3"])
    assert exc.value.code == 2
    assert "--environments" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        bench.__main__.main(["model", "--at", "0"])
    assert exc.value.code == 2
    assert "--at must be a step" in capsys.readouterr().err
