"""Test helpers for users' own multi-process swarm tests (also a pytest plugin).

``launch_swarm`` starts a real swarm (recorder, coordinator, one process per
robot) over Zenoh on a free loopback port and always reaps it::

    from swarm.app.testing import launch_swarm

    with launch_swarm("convex", tmp_path, iterations=50) as swarm:
        summary = swarm.wait()          # runs to the end, writes summary.json
    assert summary["J"][-1] > summary["J"][0]

With pytest the ``swarm_run`` fixture does the same and puts the output in the
test's ``tmp_path``; every swarm it started is reaped at teardown, whatever
the test did.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any

import pytest

from logs.reader import Recording, read_recording
from swarm.app.common import distributed_scenario
from swarm.app.launcher import Launcher
from swarm.domain.scenario import load_scenario
from transport.messages import Event, RobotState

__all__ = ["SwarmHandle", "launch_swarm", "swarm_run", "pid_alive"]


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie counts as gone): for "nothing left behind" checks."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


class SwarmHandle:
    """A running swarm: live states, then the summary and the recording."""

    def __init__(self, launcher: Launcher) -> None:
        self._launcher = launcher
        self._summary: dict[str, Any] | None = None

    @property
    def out(self) -> Path:
        return self._launcher.out

    @property
    def mcap_path(self) -> Path:
        return self._launcher.mcap_path

    @property
    def run_id(self) -> str:
        return self._launcher.run_id

    @property
    def hub(self) -> str:
        """The endpoint to connect to to join this swarm's bus (e.g. to inject traffic)."""
        return self._launcher.hub

    @property
    def pids(self) -> list[int]:
        return [c.pid for c in self._launcher.children]

    def states(self) -> dict[str, RobotState]:
        """The latest state each robot published (live, while the run goes on)."""
        return dict(self._launcher.states)

    @property
    def step(self) -> int:
        """The newest step whose targets were published (-1 before the first), live."""
        return self._launcher.last_step

    def wait_for_step(self, k: int, timeout: float = 120.0) -> None:
        """Block until the run has decided step ``k``."""
        deadline = time.monotonic() + timeout
        while self._launcher.last_step < k:
            if time.monotonic() > deadline:
                raise TimeoutError(f"step {k} not reached within {timeout:g} s (at step {self._launcher.last_step})")
            time.sleep(0.01)

    def events(self) -> list[Event]:
        """Every lifecycle event seen so far (ready, lost, stale, joined, ...), live."""
        return list(self._launcher.events)

    def wait_for_event(self, kind: str, robot_id: str, timeout: float = 60.0) -> Event:
        """Block until the coordinator announces ``kind`` ("lost", "joined", ...) for ``robot_id``."""
        deadline = time.monotonic() + timeout
        while True:
            for ev in self._launcher.events:
                if ev.kind == kind and ev.robot_id == robot_id and ev.source == "coordinator":
                    return ev
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {kind!r} event for {robot_id} within {timeout:g} s")
            time.sleep(0.01)

    def robot_pid(self, robot_id: str) -> int:
        """The pid of the newest agent process of ``robot_id``."""
        pids = [c.pid for c in self._launcher.children if c.role == "robot" and c.id == robot_id]
        if not pids:
            raise KeyError(robot_id)
        return pids[-1]

    def signal_process(self, role: str, sig: int = signal.SIGKILL) -> int:
        """Fault injection on the recorder or the coordinator; returns its pid."""
        pids = [c.pid for c in self._launcher.children if c.role == role]
        if not pids:
            raise KeyError(role)
        os.kill(pids[-1], sig)
        return pids[-1]

    def signal_robot(self, robot_id: str, sig: int = signal.SIGKILL) -> None:
        """Fault injection: send ``sig`` (SIGKILL, SIGSTOP, SIGCONT, ...) to a robot's process."""
        os.kill(self.robot_pid(robot_id), sig)

    def rejoin(self, robot_id: str) -> int:
        """Start a new agent process for ``robot_id`` that joins the run in progress; its pid."""
        return self._launcher.spawn_robot(robot_id, join=True).pid

    def wait(self) -> dict[str, Any]:
        """Run to the end; returns (and caches) the summary."""
        if self._summary is None:
            self._summary = self._launcher.wait()
        return self._summary

    @property
    def summary(self) -> dict[str, Any]:
        return self.wait()

    def recording(self) -> Recording:
        """Everything the recorder wrote (complete once ``wait()`` returned)."""
        return read_recording(self.mcap_path)


@contextmanager
def launch_swarm(
    scenario: str,
    out: Path,
    *,
    step_timeout: float = 30.0,
    port: int = 0,
    distributed: bool = False,
    lockstep: bool = False,
    _started: list[Launcher] | None = None,
    **overrides: Any,
) -> Iterator[SwarmHandle]:
    """Start a swarm for ``scenario`` (name or path) writing into ``out``; reap it on exit.

    ``overrides``: algorithm, iterations, seed (as on the command line).
    ``distributed``/``lockstep``: as ``swarm run --distributed [--lockstep]``.
    """
    sc = load_scenario(scenario).replace(**overrides)
    if distributed:
        sc = distributed_scenario(sc, overrides.get("algorithm"))
    launcher = Launcher(scenario, sc, Path(out), port=port, step_timeout=step_timeout, distributed=distributed, lockstep=lockstep)
    if _started is not None:
        _started.append(launcher)
    try:
        launcher.start()
        yield SwarmHandle(launcher)
    finally:
        launcher.stop()


def pytest_configure(config: pytest.Config) -> None:
    """Register the marker the swarm tests carry, so ``--strict-markers`` accepts it anywhere."""
    config.addinivalue_line("markers", "integration: starts real swarm processes over Zenoh (seconds to minutes)")


@pytest.fixture
def swarm_run(tmp_path: Path) -> Iterator[Callable[..., AbstractContextManager[SwarmHandle]]]:
    """``swarm_run(scenario, **overrides)`` -> context manager yielding a SwarmHandle."""
    started: list[Launcher] = []

    def start(scenario: str, **overrides: Any) -> AbstractContextManager[SwarmHandle]:
        return launch_swarm(scenario, tmp_path / f"swarm{len(started)}", _started=started, **overrides)

    try:
        yield start
    finally:
        for launcher in started:  # reaps even if the test never left the with-block cleanly
            launcher.stop()
