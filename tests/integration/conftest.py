import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest


class Cli:
    """Runs `python -m swarm ...` as a subprocess in its own session; always reaped."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []

    def start(self, *args: str, cwd: Path | None = None) -> subprocess.Popen[str]:
        p = subprocess.Popen(
            [sys.executable, "-m", "swarm", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=cwd,
            start_new_session=True,
        )
        self.procs.append(p)
        return p

    def run(self, *args: str, timeout: float = 180, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
        p = self.start(*args, cwd=cwd)
        out, err = p.communicate(timeout=timeout)
        return subprocess.CompletedProcess(p.args, p.returncode, out, err)

    def reap(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
            for pipe in (p.stdout, p.stderr):
                if pipe is not None:
                    pipe.close()


@pytest.fixture
def cli() -> Iterator[Cli]:
    c = Cli()
    try:
        yield c
    finally:
        c.reap()


@pytest.fixture(scope="session")
def convex150(tmp_path_factory):
    """One `swarm run convex --iterations 150 --seed 1 --out D` shared by the tests that read it."""
    out = tmp_path_factory.mktemp("convex150") / "D"
    proc = subprocess.run(
        [sys.executable, "-m", "swarm", "run", "convex", "--iterations", "150", "--seed", "1", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=240,
        start_new_session=True,
    )
    return proc, out
