"""The fault drill's figure: event labels never on top of each other."""

from __future__ import annotations

import json
from pathlib import Path

from bench import faults


def test_labels_closer_than_the_gap_never_share_a_row() -> None:
    steps = [133, 143, 182, 188, 285, 290, 600]
    rows = faults._rows(steps, 600.0, gap=0.18)
    assert rows == [0, 1, 2, 3, 0, 1, 0]
    for a in range(len(steps)):
        for b in range(a + 1, len(steps)):
            if rows[a] == rows[b]:
                assert steps[b] - steps[a] >= 0.18 * 600


def test_redraw_writes_the_figure_from_the_json_alone(tmp_path: Path) -> None:
    src = Path(__file__).parents[2] / "bench" / "results" / "faults.json"
    (tmp_path / "faults.json").write_text(src.read_text())
    assert faults.main(["--redraw", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "faults.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "faults.json").write_text("{not json")
    assert faults.main(["--redraw", "--out", str(tmp_path)]) == 2
    json.loads(src.read_text())  # the committed results are untouched
