import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest


class Proc:
    """A `python -m swarm ...` child whose output is collected as it comes."""

    def __init__(self, args: list[str], cwd: Path | None, env: dict[str, str] | None = None, prefix: list[str] | None = None) -> None:
        self.popen = subprocess.Popen(
            [*(prefix or []), sys.executable, "-m", "swarm", *args],  # prefix: e.g. 'ip netns exec NS' (it execs: same pid)
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=cwd,
            env=env,
            start_new_session=True,
        )
        self.pid = self.popen.pid
        self._out: list[str] = []
        self._err: list[str] = []
        self._threads = [
            threading.Thread(target=self._drain, args=(self.popen.stdout, self._out), daemon=True),
            threading.Thread(target=self._drain, args=(self.popen.stderr, self._err), daemon=True),
        ]
        for t in self._threads:
            t.start()

    @staticmethod
    def _drain(pipe, sink: list[str]) -> None:
        for line in pipe:
            sink.append(line)
        pipe.close()

    @property
    def stdout(self) -> str:
        return "".join(self._out)

    @property
    def stderr(self) -> str:
        return "".join(self._err)

    @property
    def returncode(self) -> int | None:
        return self.popen.returncode

    def poll(self) -> int | None:
        return self.popen.poll()

    def wait_for_output(self, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while text not in self.stderr + self.stdout:
            if self.popen.poll() is not None or time.monotonic() > deadline:
                status = self.popen.poll()
                how = "timed out" if status is None else f"exited with status {status}"
                raise AssertionError(f"never printed {text!r} ({how}); stderr so far:\n{self.stderr}\nstdout so far:\n{self.stdout}")
            time.sleep(0.05)

    def wait(self, timeout: float) -> int:
        rc = self.popen.wait(timeout=timeout)
        for t in self._threads:
            t.join(timeout=5)
        return rc


class Cli:
    """Runs `python -m swarm ...` as subprocesses in their own sessions; always reaped."""

    def __init__(self) -> None:
        self.procs: list[Proc] = []

    def start(self, *args: str, cwd: Path | None = None, env: dict[str, str] | None = None, prefix: list[str] | None = None) -> Proc:
        p = Proc(list(args), cwd, env, prefix)
        self.procs.append(p)
        return p

    def run(self, *args: str, timeout: float = 180, cwd: Path | None = None, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
        p = self.start(*args, cwd=cwd, env=env)
        p.wait(timeout)
        return subprocess.CompletedProcess(p.popen.args, p.returncode, p.stdout, p.stderr)

    def reap(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait(timeout=10)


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
