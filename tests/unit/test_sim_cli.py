"""``swarm sim`` and ``swarm coverage`` through ``swarm.app.cli.main`` (in process)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm.app import cli
from swarm.domain.scenario import load_scenario
from swarm.app.sim import simulate

SUMMARY_KEYS = {
    "scenario",
    "algorithm",
    "seed",
    "iterations",
    "robots",
    "J",
    "J_true",
    "positions",
    "final_positions",
    "scenario_source",
    "scenario_toml",
    "wall_s",
    "loop_s",
}


def test_sim_writes_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "D"
    assert cli.main(["sim", "convex", "--iterations", "20", "--seed", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary) <= SUMMARY_KEYS | {"distance"}
    assert (summary["scenario"], summary["algorithm"], summary["seed"], summary["iterations"]) == ("convex", "explore", 1, 20)
    assert summary["robots"] == [{"id": f"r{i}", "range": 3.5} for i in range(1, 5)]
    assert len(summary["J"]) == 20
    assert len(summary["J_true"]) == 20
    assert len(summary["positions"]) == 20
    assert summary["final_positions"] == summary["positions"][-1]
    np.testing.assert_array_equal(summary["positions"][0], load_scenario("convex").starts)
    assert all(0.0 < j <= 1.0 for j in summary["J"])
    assert summary["J"] == summary["J_true"]  # noiseless: what the coordinator measured is the truth
    assert summary["loop_s"] <= summary["wall_s"]

    # The same run in process gives the same numbers, bit for bit, through JSON.
    again = simulate(load_scenario("convex").replace(iterations=20, seed=1))
    assert again.J == summary["J"]
    assert again.positions == summary["positions"]

    captured = capsys.readouterr()
    assert f"wrote {out / 'summary.json'}" in captured.out
    assert "step 20/20" in captured.err  # progress goes to stderr


def test_sim_overrides_algorithm(tmp_path: Path) -> None:
    argv = ["sim", "convex", "--algorithm", "spsa", "--iterations", "6", "--seed", "3", "--out", str(tmp_path), "--quiet"]
    assert cli.main(argv) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (summary["algorithm"], summary["seed"], len(summary["J"])) == ("spsa", 3, 6)


@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["sim", "convex", "--iterations", "0"], "--iterations: must be at least 1, got 0"),
        (["sim", "no-such-scenario"], "no such file, and not a built-in scenario"),
        (["coverage", "convex", "--positions", "1,1;2,2"], "expected 4 positions"),
        (["coverage", "convex", "--positions", "1,1;2,2;3,x;4,4"], "position 3: expected 'x,y', got '3,x'"),
        (["coverage", "convex", "--positions", "1,1;2,2;3,nan;4,4"], "position 3: not finite"),
        (["coverage", "convex", "--positions", "1,1;2,2;30,3;4,4"], "position 3 (30, 3) of robot r3 is not in free space"),
        (["coverage", "obstacles3", "--positions", "1.5,1.5;6,5;1.5,2.5"], "position 2 (6, 5) of robot r2 is not in free space"),
    ],
)
def test_user_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], expect: str) -> None:
    if argv[0] == "sim":
        argv = [*argv, "--out", str(tmp_path / "out"), "--quiet"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"swarm {argv[0]}: error: ")
    assert expect in err
    assert not (tmp_path / "out").exists()


def test_coverage_prints_noiseless_J(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["coverage", "convex"]) == 0
    at_start = json.loads(capsys.readouterr().out)
    assert at_start["free_area"] == pytest.approx(100.0)
    assert cli.main(["coverage", "convex", "--positions", "2.5,2.5;7.5,2.5;2.5,7.5;7.5,7.5"]) == 0
    spread = json.loads(capsys.readouterr().out)
    # r = 3.5 m discs on the four centroids miss only slivers at the quadrants'
    # corners (3.54 m away); huddled at the start they overlap heavily.
    assert spread["J"] > 0.97 > 0.5 > at_start["J"] > 0.0


def test_runs_started_together_get_their_own_directories(tmp_path: Path) -> None:
    # Four sims started in the same second, in one working directory, with the default --out.
    argv = [sys.executable, "-m", "swarm", "sim", "convex", "--iterations", "3", "--quiet"]
    procs = [subprocess.Popen([*argv, "--seed", str(s)], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for s in range(4)]
    try:
        for p in procs:
            _, err = p.communicate(timeout=120)
            assert p.returncode == 0, err
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    summaries = sorted((tmp_path / "runs").glob("*/summary.json"))
    assert len(summaries) == 4, summaries
    assert sorted(json.loads(s.read_text())["seed"] for s in summaries) == [0, 1, 2, 3]


def test_a_non_empty_out_is_refused_unless_forced(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    argv = ["sim", "convex", "--iterations", "2", "--out", str(out), "--quiet"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert f"--out {out}: exists and is not empty" in err and "--force" in err
    assert not (out / "summary.json").exists()
    assert cli.main([*argv, "--force"]) == 0
    assert (out / "summary.json").exists() and (out / "notes.txt").read_text() == "mine"


def test_a_closed_pipe_is_not_a_traceback() -> None:
    # `swarm scenarios --json | head -c 1`: the reader is gone before the output is written.
    proc = subprocess.Popen([sys.executable, "-m", "swarm", "scenarios", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    proc.stdout.close()
    _, err = proc.communicate(timeout=60)
    assert b"Traceback" not in err and b"BrokenPipeError" not in err, err.decode()
    assert proc.returncode == 141


def test_version() -> None:
    from swarm.domain import __version__

    res = subprocess.run([sys.executable, "-m", "swarm", "--version"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == f"swarm-coverage {__version__}"


def test_report_draws_a_summary_of_a_toml_scenario_even_after_the_file_is_gone(tmp_path: Path) -> None:
    toml = tmp_path / "mine.toml"
    toml.write_text(load_scenario("obstacles3").text)
    assert cli.main(["sim", str(toml), "--iterations", "3", "--out", str(tmp_path / "s"), "--quiet"]) == 0
    toml.unlink()  # the summary carries its scenario
    assert cli.main(["report", str(tmp_path / "s" / "summary.json"), "-o", str(tmp_path / "f.png")]) == 0
    assert (tmp_path / "f.png").stat().st_size > 1000


@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["robot", "convex", "--id", "r1", "--connect", "127.0.0.1:7447"], "--connect '127.0.0.1:7447': an endpoint is PROTOCOL/HOST:PORT"),
        (["robot", "convex", "--id", "r1", "--connect", "tcp/127.0.0.1"], "expected tcp/HOST:PORT"),
        (["robot", "convex", "--id", "r1", "--listen", "tcp/127.0.0.1:70000"], "port 70000 is out of range"),
        (["run", "convex", "--port", "99999", "--quiet"], "--port 99999: out of range"),
        (["record", "--out", "x.mcap", "--connect", "tcp/127.0.0.1:0"], "port 0 is out of range (1-65535)"),
    ],
)
def test_bad_endpoints_are_named_without_zenoh_internals(tmp_path: Path, argv: list[str], expect: str) -> None:
    res = subprocess.run([sys.executable, "-m", "swarm", *argv], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert expect in res.stderr and ".rs:" not in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_a_port_in_use_is_said_so(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        argv = [sys.executable, "-m", "swarm", "robot", "convex", "--id", "r1", "--listen", f"tcp/127.0.0.1:{port}", "--startup-timeout", "1"]
        res = subprocess.run(argv, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert res.returncode == 2 and f"--listen tcp/127.0.0.1:{port}: the address is already in use" in res.stderr, res.stderr


def test_a_router_open_to_the_network_in_the_clear_warns() -> None:
    proc = subprocess.Popen([sys.executable, "-m", "swarm", "router", "--listen", "tcp/0.0.0.0:0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline()
    finally:
        proc.terminate()
        proc.communicate(timeout=30)
    assert first.startswith("swarm router: warning: listening on tcp/0.0.0.0:0 in the clear"), first


_NO_FFMPEG = [("x.mp4", "writing MP4 needs ffmpeg on the PATH")] if shutil.which("ffmpeg") is None else []


@pytest.mark.parametrize(("name", "expect"), [("x.avi", "unknown animation format '.avi'"), ("x", "unknown animation format '(no suffix)'"), *_NO_FFMPEG])
def test_an_animation_format_that_cannot_be_written_is_refused_first(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, expect: str) -> None:
    assert cli.main(["sim", "convex", "--iterations", "2", "--out", str(tmp_path / "s"), "--quiet"]) == 0
    fig = tmp_path / "f.png"
    assert cli.main(["report", str(tmp_path / "s" / "summary.json"), "-o", str(fig), "--animate", str(tmp_path / name)]) == 2
    assert expect in capsys.readouterr().err
    assert not fig.exists()


@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["certs", "C", "--robots", "r1", "--days", "1000000000"], "--days must be between 1 and 36500"),
        (["certs", "C", "--robots", "r1", "--host", "rö.lan"], "--host 'rö.lan': expected an ASCII DNS name"),
        (["record", "--out", "."], "--out .: is a directory"),
        (["record", "--out", "nowhere/x.mcap"], "nowhere is not a directory"),
        (["run", "convex", "--step-timeout", "nan", "--quiet"], "--step-timeout nan: must be between"),
        (["run", "convex", "--step-timeout", "0", "--quiet"], "--step-timeout 0.0: must be between"),
        (["coordinator", "convex", "--step-timeout", "-1"], "--step-timeout -1.0: must be between"),
        (["sim", "convex", "--seed", "-1", "--quiet"], "--seed: must be between 0 and 2^63 - 1, got -1"),
        (["sim", "convex", "--out", "f.txt", "--quiet"], "--out f.txt: exists and is not a directory"),
    ],
)
def test_bad_command_lines_exit_2_naming_the_flag(tmp_path: Path, argv: list[str], expect: str) -> None:
    (tmp_path / "f.txt").write_text("a file, not a directory")
    res = subprocess.run([sys.executable, "-m", "swarm", *argv], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert res.returncode == 2, res.stdout + res.stderr
    assert expect in res.stderr and "Traceback" not in res.stderr, res.stderr

