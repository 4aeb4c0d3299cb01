"""A third-party optimizer, pip-installed, runs in sim, over real processes, and verifies in replay.

``examples/swarm-hillclimb`` is a separate package with its own pyproject.toml
that registers ``hillclimb`` in the ``swarm.optimizers`` entry-point group. It
is installed with pip into a directory of its own (``--target``) that only these
tests put on ``PYTHONPATH``, so the rest of the suite never sees it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "swarm-hillclimb"

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    target = tmp_path_factory.mktemp("site")
    pip = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target), str(EXAMPLE)]
    res = subprocess.run(pip, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (target / "swarm_hillclimb-0.1.0.dist-info" / "entry_points.txt").exists()
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), os.environ.get("PYTHONPATH", "")])}


def test_installed_plugin_runs_in_sim_run_and_replay_check(cli, plugin_env: dict[str, str], tmp_path: Path) -> None:
    listed = cli.run("sim", "--help", env=plugin_env, cwd=tmp_path, timeout=300)
    assert "hillclimb" in listed.stdout

    sim = cli.run("sim", "convex", "--algorithm", "hillclimb", "--iterations", "40", "--seed", "2", "--out", "sim", "--quiet", env=plugin_env, cwd=tmp_path, timeout=300)
    assert sim.returncode == 0, sim.stderr
    run = cli.run("run", "convex", "--algorithm", "hillclimb", "--iterations", "40", "--seed", "2", "--out", "run", "--quiet", env=plugin_env, cwd=tmp_path, timeout=300)
    assert run.returncode == 0, run.stderr

    s_sim = json.loads((tmp_path / "sim" / "summary.json").read_text())
    s_run = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s_run["algorithm"] == "hillclimb"
    assert s_run["J"] == s_sim["J"]  # the same J sequence, bit for bit, in one process and in six
    assert s_run["J"][-1] > s_run["J"][0] + 0.08  # and it does climb (at most 0.25 m per robot per step)

    check = cli.run("replay", "run/run.mcap", "--check", env=plugin_env, cwd=tmp_path, timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr
    assert check.stdout.strip() == "verified 40 steps"


def test_without_the_plugin_the_name_is_refused_listing_the_installed_ones(cli, plugin_env: dict[str, str], tmp_path: Path) -> None:
    from swarm.domain import optimizer_names

    if "hillclimb" in optimizer_names():
        pytest.skip("swarm-hillclimb is installed in this environment too (pip install ./examples/swarm-hillclimb)")
    bare = {k: v for k, v in plugin_env.items() if k != "PYTHONPATH"}
    res = cli.run("sim", "convex", "--algorithm", "hillclimb", "--quiet", env=bare, cwd=tmp_path, timeout=300)
    assert res.returncode == 2
    assert "invalid choice: 'hillclimb'" in res.stderr and "'cao'" in res.stderr
    toml = tmp_path / "hc.toml"
    toml.write_text('[environment]\nboundary = [[0,0],[8,0],[8,8],[0,8]]\n[[robots]]\nstart = [1, 1]\nrange = 3\n[optimizer]\nalgorithm = "hillclimb"\n')
    res = cli.run("sim", str(toml), "--quiet", env=bare, cwd=tmp_path, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "optimizer.algorithm: unknown algorithm 'hillclimb' (installed: baseline, cao, " in res.stderr
