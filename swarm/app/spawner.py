"""Start a team's robot processes by forking one interpreter that has imported them once.

A robot started as a fresh interpreter spends about 0.3 s of CPU importing numpy,
shapely and zenoh before it does anything; 64 of them on 2 cores took 14.5 s to
start. ``swarm run`` instead starts one spawner (``python -m swarm.app.zygote``:
a fresh interpreter with no Zenoh session, so nothing in it is unsafe to fork),
which imports the robot's code once and forks one process per robot it is asked
for. Each robot is still its own OS process: its own session (process group), its
own log, Zenoh session and certificate, started with the arguments
``swarm robot`` would be given.

The spawner forks twice per robot and the middle process exits at once, so the
robot is orphaned to the launcher, which has made itself a child subreaper
(Linux ``PR_SET_CHILD_SUBREAPER``): the robots are the launcher's own children,
waited for, signalled and reaped like any other. Elsewhere (no subreaper) the
launcher starts every robot as a fresh interpreter.

Protocol, one JSON line each way per robot: the launcher writes
``{"argv": [...], "log": PATH, "env": {...}}`` (``argv`` as after ``swarm``), the
spawner answers ``{"pid": N}`` or ``{"error": "..."}``; at end of input it exits.
"""

from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys
import time

__all__ = ["Spawner", "ForkedProcess", "become_subreaper"]

_PR_SET_CHILD_SUBREAPER = 36


def become_subreaper() -> bool:
    """Make this process adopt its orphaned descendants (Linux); False where it cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(_PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


class ForkedProcess:
    """A child this process did not start itself but adopted, with the part of Popen's interface the launcher uses."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:
                self.returncode = 0  # reaped by someone else: its status is gone (Popen says 0 here too)
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        delay = 0.0005
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout or 0.0)
            time.sleep(delay)
            delay = min(2 * delay, 0.05)  # as Popen.wait(timeout) does
        assert self.returncode is not None
        return self.returncode


class Spawner:
    """The launcher's side: start the spawner process, ask it for robots, close it."""

    def __init__(self, env: dict[str, str]) -> None:
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "swarm.app.zygote"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, start_new_session=True
        )

    def spawn(self, argv: list[str], log_path: str, env: dict[str, str]) -> ForkedProcess:
        """A robot process running ``swarm <argv>``, its output to ``log_path``; raises OSError if the spawner failed."""
        assert self._proc.stdin is not None and self._proc.stdout is not None
        try:
            self._proc.stdin.write((json.dumps({"argv": argv, "log": log_path, "env": env}) + "\n").encode())
            self._proc.stdin.flush()
            line = self._proc.stdout.readline()
        except (BrokenPipeError, ValueError) as exc:
            raise OSError(f"the robot spawner (pid {self._proc.pid}) is gone: {exc}") from exc
        if not line:
            raise OSError(f"the robot spawner (pid {self._proc.pid}) exited with status {self._proc.wait()}")
        reply = json.loads(line)
        if "pid" not in reply:
            raise OSError(f"the robot spawner could not start a robot: {reply.get('error')}")
        return ForkedProcess(int(reply["pid"]))

    def close(self) -> None:
        """End the spawner (the robots it started live on) and reap it."""
        try:
            if self._proc.stdin:
                self._proc.stdin.close()
            self._proc.wait(timeout=5.0)
        except (OSError, subprocess.TimeoutExpired):
            self._proc.kill()
            self._proc.wait()
        finally:
            if self._proc.stdout:
                self._proc.stdout.close()
