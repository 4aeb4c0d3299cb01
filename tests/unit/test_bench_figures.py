"""The exploration figure's command line: bad input is a message and exit 2, never a traceback."""

from __future__ import annotations

import pytest

from bench.figures import main


def test_an_unknown_environment_is_named_and_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["office"]) == 2
    err = capsys.readouterr().err
    assert "unknown environment 'office'" in err and "FAMILY+SEED" in err and "Traceback" not in err


def test_too_few_iterations_for_the_snapshots_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["office100", "--iterations", "100"])
    assert e.value.code == 2
    assert "--iterations must be more than 150" in capsys.readouterr().err
