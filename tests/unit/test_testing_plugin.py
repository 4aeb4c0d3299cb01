"""The pytest plug-in works in a project that is not this one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def test_the_integration_marker_is_registered_by_the_plugin(tmp_path: Path) -> None:
    (tmp_path / "test_theirs.py").write_text("import pytest\npytestmark = pytest.mark.integration\n\ndef test_x(swarm_run):\n    assert callable(swarm_run)\n")
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "--strict-markers", "-p", "no:cacheprovider", "test_theirs.py"], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert "1 passed" in res.stdout
