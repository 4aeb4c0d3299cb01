"""Process helpers shared by the integration tests."""

import subprocess
import time

from swarm.app.testing import pid_alive

__all__ = ["pid_alive", "swarm_children_of", "wait_until"]


def swarm_children_of(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]



def wait_until(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)
